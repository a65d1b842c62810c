"""MatterSim drop-in benchmarks (the three loops VLN code runs most).

  1. DUET's 36-view candidate loop over every viewpoint of the 90 scans
     (380,412 views, every field of every navigable location read);
  2. a 64-agent batch stepping 2,000 times (move to a neighbour when one is
     in view, else turn);
  3. the first episode of a fresh process (interpreter start, import,
     initialize, first newEpisode).

Usage: python bench_mattersim.py CONNECTIVITY_DIR [--reps N] [--json]
Prints medians over N repetitions (default 3).
"""

import argparse
import json
import math
import statistics
import subprocess
import sys
import time

import MatterSim


def make_sim(nav_dir, batch=1):
    sim = MatterSim.Simulator()
    sim.setNavGraphPath(nav_dir)
    sim.setRenderingEnabled(False)
    sim.setDiscretizedViewingAngles(True)
    sim.setCameraResolution(640, 480)
    sim.setCameraVFOV(math.radians(60))
    sim.setBatchSize(batch)
    sim.initialize()
    return sim


def viewpoints(nav_dir):
    import pathlib
    out = []
    for f in sorted(pathlib.Path(nav_dir).glob("*_connectivity.json")):
        scan = f.name[: -len("_connectivity.json")]
        out += [(scan, v["image_id"]) for v in json.loads(f.read_text()) if v["included"]]
    return out


def duet_loop(nav_dir, vps):
    sim = make_sim(nav_dir)
    views = 0
    acc = 0.0
    t = time.perf_counter()
    for scan, vp in vps:
        for ix in range(36):
            if ix == 0:
                sim.newEpisode([scan], [vp], [0], [math.radians(-30)])
            elif ix % 12 == 0:
                sim.makeAction([0], [1.0], [1.0])
            else:
                sim.makeAction([0], [1.0], [0])
            state = sim.getState()[0]
            assert state.viewIndex == ix
            for loc in state.navigableLocations[1:]:
                acc += loc.rel_heading + loc.rel_elevation + loc.rel_distance
                acc += loc.x + loc.y + loc.z + loc.ix + len(loc.viewpointId)
            views += 1
    return time.perf_counter() - t, views


def batch_steps(nav_dir, vps, agents=64, steps=2000):
    sim = make_sim(nav_dir, agents)
    starts = [vps[(k * 7919) % len(vps)] for k in range(agents)]
    sim.newEpisode([s for s, _ in starts], [v for _, v in starts], [0.0] * agents, [0.0] * agents)
    states = sim.getState()
    t = time.perf_counter()
    for _ in range(steps):
        index, heading = [], []
        for s in states:
            n = len(s.navigableLocations)
            index.append(1 if n > 1 else 0)
            heading.append(0.0 if n > 1 else 1.0)
        sim.makeAction(index, heading, [0.0] * agents)
    return time.perf_counter() - t


FIRST = """
import time, math
t0 = time.perf_counter()
import MatterSim
sim = MatterSim.Simulator()
sim.setNavGraphPath({nav!r})
sim.setRenderingEnabled(False)
sim.setDiscretizedViewingAngles(True)
sim.setCameraResolution(640, 480)
sim.setCameraVFOV(math.radians(60))
sim.initialize()
sim.newEpisode([{scan!r}], [{vp!r}], [0], [0])
sim.getState()[0].navigableLocations
print(time.perf_counter() - t0)
"""


def first_episode(nav_dir, scan, vp):
    t = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", FIRST.format(nav=nav_dir, scan=scan, vp=vp)],
                         check=True, capture_output=True, text=True)
    return time.perf_counter() - t, float(out.stdout)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("connectivity")
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    vps = viewpoints(a.connectivity)
    duet, batch, first, first_inner = [], [], [], []
    for _ in range(a.reps):
        s, views = duet_loop(a.connectivity, vps)
        duet.append(s)
        batch.append(batch_steps(a.connectivity, vps))
        w, inner = first_episode(a.connectivity, *vps[0])
        first.append(w)
        first_inner.append(inner)
    res = {
        "duet_36_view_loop_s": statistics.median(duet),
        "views": views,
        "batch64_2000_steps_s": statistics.median(batch),
        "first_episode_process_s": statistics.median(first),
        "first_episode_in_process_s": statistics.median(first_inner),
        "reps": a.reps,
    }
    if a.json:
        print(json.dumps(res))
    else:
        print(f"DUET 36-view loop, {views} views: {res['duet_36_view_loop_s']:.2f} s (median of {a.reps})")
        print(f"64 agents x 2,000 steps:        {res['batch64_2000_steps_s']:.2f} s")
        print(f"first episode, fresh process:   {res['first_episode_process_s']:.2f} s "
              f"({res['first_episode_in_process_s']:.3f} s from import)")


if __name__ == "__main__":
    main()
