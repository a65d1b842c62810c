"""MatterSim drop-in: upstream's numbers, call shapes and errors.

Oracles: the worked example of shared/MATTERSIM.md (the master simulator's
own output), upstream's motion tables (src/test/main.cpp), geometric
invariants recomputed here in float64 from the raw connectivity JSON, and
cosmo's own candidate table (`cosmo env candidates`).
"""

import json
import math
import os
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest

import MatterSim

FIXTURES = Path(__file__).resolve().parents[2] / "tests" / "fixtures" / "connectivity"
FIX_SCAN = "8194nk5LbLH"
FIX_VP = "c9e8dc09263e4d0da77d16de0ecddd39"


def duet_sim(nav_dir, batch=1):
    """The simulator exactly as DUET's environment configures it."""
    sim = MatterSim.Simulator()
    sim.setNavGraphPath(str(nav_dir))
    sim.setRenderingEnabled(False)
    sim.setDiscretizedViewingAngles(True)
    sim.setCameraResolution(640, 480)
    sim.setCameraVFOV(math.radians(60))
    sim.setBatchSize(batch)
    sim.initialize()
    return sim


def duet_candidates(sim, scan, vp):
    """DUET's 36-view candidate loop: per neighbour the closest view."""
    adj = {}
    for ix in range(36):
        if ix == 0:
            sim.newEpisode([scan], [vp], [0], [math.radians(-30)])
        elif ix % 12 == 0:
            sim.makeAction([0], [1.0], [1.0])
        else:
            sim.makeAction([0], [1.0], [0])
        state = sim.getState()[0]
        assert state.viewIndex == ix
        for j, loc in enumerate(state.navigableLocations[1:]):
            dist = math.sqrt(loc.rel_heading**2 + loc.rel_elevation**2)
            if loc.viewpointId not in adj or dist < adj[loc.viewpointId]["distance"]:
                adj[loc.viewpointId] = {
                    "pointId": ix,
                    "idx": j + 1,
                    "distance": dist,
                    "position": (loc.x, loc.y, loc.z),
                }
    return adj


class TestWorkedExample:
    def test_matches_the_master_simulator_to_the_last_digit(self, connectivity):
        sim = duet_sim(connectivity)
        sim.setDiscretizedViewingAngles(False)  # ignored after initialize
        sim.newEpisode(["2t7WUuJeko7"], ["1e6b606b44df4a6086c0f97e826d4d15"], [0], [0])
        state = sim.getState()[0]
        here, a, b = state.navigableLocations
        assert (here.ix, here.x, here.y, here.z) == (
            5, 3.597759962081909, -0.8373559713363647, 1.6888400316238403)
        assert (here.rel_heading, here.rel_elevation, here.rel_distance) == (0, 0, 0)
        assert a.viewpointId == "1e3a672fa1d24d668866455162e5b58a"
        assert (a.ix, a.x, a.y, a.z) == (
            14, 4.036190032958984, 1.1155099868774414, 1.6589200496673584)
        assert (a.rel_heading, a.rel_elevation, a.rel_distance) == (
            0.22084417939186096, -0.014947844872256984, 2.001699447631836)
        assert b.viewpointId == "c2e11b94c07a4d6c85cc60286f586a02"
        assert (b.ix, b.rel_heading, b.rel_elevation, b.rel_distance) == (
            35, -0.3728056252002716, -0.008469402657867383, 1.8006309270858765)


DH = [-20, -360, 371, 89, 90, -90, -180, -180, -180, 0]
DE = [0, -36, -30, -10, 0, 90, 5, -10, -40, 0]


def motion(connectivity, discretized, headings, elevations, views):
    sim = MatterSim.Simulator()
    sim.setNavGraphPath(str(connectivity))
    sim.setRenderingEnabled(False)
    sim.setCameraResolution(200, 100)
    sim.setCameraVFOV(math.radians(45))
    sim.setDiscretizedViewingAngles(discretized)
    sim.setBatchSize(2)
    lo, hi = (-10, 10) if discretized else (-40, 50)
    assert sim.setElevationLimits(math.radians(lo), math.radians(hi))
    sim.initialize()
    sim.newEpisode(["2t7WUuJeko7", "17DRP5sb8fy"],
                   ["cc34e9176bfe47ebb23c58c165203134", "5b9b2794954e4694a45fc424a8643081"],
                   [math.radians(10)] * 2, [math.radians(10)] * 2)
    states = sim.getState()  # live: read again after every action
    starts = [s.location.viewpointId for s in states]
    visited = [set(), set()]
    for t in range(10):
        index = []
        for k, s in enumerate(states):
            assert s.step == t
            assert math.degrees(s.heading) == pytest.approx(headings[t], abs=1e-9)
            assert math.degrees(s.elevation) == pytest.approx(elevations[t], abs=1e-9)
            assert s.viewIndex == views[t]
            index.append(t % len(s.navigableLocations))
        targets = [s.navigableLocations[i].viewpointId for s, i in zip(states, index)]
        sim.makeAction(index, [math.radians(DH[t])] * 2, [math.radians(DE[t])] * 2)
        for k, s in enumerate(states):
            assert s.location.viewpointId == targets[k]
            assert s.navigableLocations[0].viewpointId == targets[k]
            visited[k].add(targets[k])
    # Upstream's own test never clears its action vector, so its agents
    # never leave the start; these do.
    for k in range(2):
        assert visited[k] - {starts[k]}, f"agent {k} never moved"


class TestMotion:
    def test_continuous_motion_follows_upstreams_table(self, connectivity):
        motion(connectivity, False,
               [10, 350, 350, 1, 90, 180, 90, 270, 90, 270],
               [10, 10, -26, -40, -40, -40, 50, 50, 40, 0], [0] * 10)

    def test_discrete_motion_follows_upstreams_table(self, connectivity):
        motion(connectivity, True,
               [0, 330, 300, 330, 0, 30, 0, 330, 300, 270],
               [0, 0, -30, -30, -30, -30, 0, 30, 0, -30],
               [12, 23, 10, 11, 0, 1, 12, 35, 22, 9])

    def test_a_walk_moves_along_graph_edges_and_counts_steps(self):
        sim = duet_sim(FIXTURES)
        sim.newEpisode([FIX_SCAN], [FIX_VP], [0], [0])
        raw = json.loads((FIXTURES / f"{FIX_SCAN}_connectivity.json").read_text())
        ids = [v["image_id"] for v in raw]
        state = sim.getState()[0]
        path = [state.location.viewpointId]
        for step in range(1, 40):
            nav = state.navigableLocations
            if len(nav) > 1:
                sim.makeAction([1], [0], [0])
            else:
                sim.makeAction([0], [1], [0])  # turn until something is in view
            assert state.step == step
            here = state.location.viewpointId
            if here != path[-1]:
                a, b = ids.index(path[-1]), ids.index(here)
                assert raw[a]["unobstructed"][b] and raw[b]["included"]
                path.append(here)
        assert len(set(path)) >= 3, path


class TestCallShapes:
    def test_v01_scalar_calls_and_snapshot_state(self):
        sim = MatterSim.Simulator()
        sim.setNavGraphPath(str(FIXTURES))
        sim.setRenderingEnabled(False)
        sim.setCameraResolution(640, 480)
        sim.setCameraVFOV(math.radians(60))
        sim.init()
        sim.newEpisode(FIX_SCAN, FIX_VP, 0.5, 0)
        state = sim.getState()
        assert isinstance(state, MatterSim.SimState)
        assert state.scanId == FIX_SCAN and state.step == 0
        assert state.heading == 0.5
        loc = state.navigableLocations[0]
        assert loc.point == [loc.x, loc.y, loc.z]
        n = len(state.navigableLocations)
        sim.makeAction(n - 1, 0.1, 0.0)
        # v0.1's getState() is a copy: the old one keeps its values.
        assert state.step == 0 and state.heading == 0.5
        assert sim.getState().step == 1
        assert sim.getState().heading == pytest.approx(0.6)

    def test_v01_empty_viewpoint_is_a_random_start(self):
        sim = MatterSim.Simulator()
        sim.setNavGraphPath(str(FIXTURES))
        sim.setRenderingEnabled(False)
        sim.init()
        sim.newEpisode(FIX_SCAN, "", 0, 0)
        raw = json.loads((FIXTURES / f"{FIX_SCAN}_connectivity.json").read_text())
        included = {v["image_id"] for v in raw if v["included"]}
        assert sim.getState().location.viewpointId in included

    def test_batched_states_are_live(self):
        sim = duet_sim(FIXTURES, batch=2)
        sim.newEpisode([FIX_SCAN] * 2, [FIX_VP] * 2, [0, math.pi], [0, 0])
        a, b = sim.getState()
        sim.makeAction([0, 0], [1, -1], [0, 1])
        assert (a.step, b.step) == (1, 1)
        assert a.viewIndex == 13 and b.viewIndex == 29

    def test_longer_lists_are_accepted_and_tuples_work(self):
        sim = duet_sim(FIXTURES)
        sim.newEpisode((FIX_SCAN, "x"), (FIX_VP, "y"), (0.0, 1.0), (0.0, 0.0))
        sim.makeAction([0, 99], [0, 0], [0, 0])
        assert sim.getState()[0].step == 1

    def test_images_are_zeros_of_the_camera_size(self):
        sim = duet_sim(FIXTURES)
        sim.newEpisode([FIX_SCAN], [FIX_VP], [0], [0])
        state = sim.getState()[0]
        rgb, depth = np.array(state.rgb, copy=False), np.array(state.depth, copy=False)
        assert rgb.shape == (480, 640, 3) and rgb.dtype == np.uint8 and not rgb.any()
        assert depth.shape == (480, 640, 1) and depth.dtype == np.uint16 and not depth.any()
        sim.setCameraResolution(64, 32)  # applies at once, as upstream
        assert state.rgb.shape == (32, 64, 3)

    def test_every_upstream_name_is_there(self):
        for name in ["setDatasetPath", "setNavGraphPath", "setRenderingEnabled",
                     "setCameraResolution", "setCameraVFOV", "setElevationLimits",
                     "setDiscretizedViewingAngles", "setRestrictedNavigation",
                     "setPreloadingEnabled", "setDepthEnabled", "setBatchSize",
                     "setCacheSize", "setSeed", "initialize", "init", "newEpisode",
                     "newRandomEpisode", "getState", "makeAction", "close",
                     "resetTimers", "timingInfo"]:
            assert callable(getattr(MatterSim.Simulator, name)), name
        for name in ["scanId", "step", "rgb", "depth", "location", "heading",
                     "elevation", "viewIndex", "navigableLocations"]:
            assert hasattr(MatterSim.SimState, name), name
        for name in ["viewpointId", "ix", "x", "y", "z", "rel_heading",
                     "rel_elevation", "rel_distance", "point"]:
            assert hasattr(MatterSim.ViewPoint, name), name
        assert repr(MatterSim.Simulator).startswith("<class 'MatterSim.Simulator'")

    def test_random_episodes_follow_the_seed(self):
        def run(seed):
            sim = MatterSim.Simulator()
            sim.setNavGraphPath(str(FIXTURES))
            sim.setRenderingEnabled(False)
            sim.setSeed(seed)
            sim.setBatchSize(6)
            sim.initialize()
            sim.newRandomEpisode([FIX_SCAN] * 6)
            return [(s.location.viewpointId, s.heading, s.elevation) for s in sim.getState()]
        assert run(5) == run(5)
        assert run(5) != run(6)
        assert all(0 <= h < 2 * math.pi and e == 0 for _, h, e in run(5))

    def test_timers(self):
        sim = duet_sim(FIXTURES)
        sim.newEpisode([FIX_SCAN], [FIX_VP], [0], [0])
        assert "Rendered 0 frames" in sim.timingInfo()
        sim.resetTimers()
        sim.close()
        with pytest.raises(RuntimeError):
            sim.makeAction([0], [0], [0])


class TestErrors:
    def test_rendering_on_is_refused_with_the_fix(self):
        sim = MatterSim.Simulator()
        sim.setNavGraphPath(str(FIXTURES))
        with pytest.raises(RuntimeError, match=re.escape("call setRenderingEnabled(False) before initialize()")):
            sim.initialize()
        with pytest.raises(RuntimeError, match="setRenderingEnabled"):
            sim.newEpisode([FIX_SCAN], [FIX_VP], [0], [0])

    def test_missing_graph_folder(self, tmp_path):
        sim = MatterSim.Simulator()
        sim.setRenderingEnabled(False)
        sim.setNavGraphPath(str(tmp_path / "nope"))
        with pytest.raises(ValueError, match=re.escape(
                f"MatterSim: Could not open list of scans at: {tmp_path / 'nope' / 'scans.txt'}, is path valid?")):
            sim.initialize()

    def test_unknown_viewpoint(self):
        sim = duet_sim(FIXTURES)
        with pytest.raises(ValueError, match=re.escape(
                "MatterSim: Could not find viewpointId: abc, is viewpoint id valid?")):
            sim.newEpisode([FIX_SCAN], ["abc"], [0], [0])

    def test_excluded_viewpoint_is_refused_and_others_keep_their_raw_index(self, tmp_path):
        # Three viewpoints along +y; the middle one is excluded.
        def vp(name, y, included, unobstructed):
            pose = [0.0] * 16
            pose[7], pose[11] = y, 1.5
            return {"image_id": name, "pose": pose, "included": included,
                    "unobstructed": unobstructed}
        scan = [vp("a", 0, True, [False, True, True]), vp("b", 1, False, [True, False, True]),
                vp("c", 2, True, [True, True, False])]
        (tmp_path / "line_connectivity.json").write_text(json.dumps(scan))
        sim = duet_sim(tmp_path)
        with pytest.raises(ValueError, match=re.escape(
                "MatterSim: ViewpointId: b, is excluded from the connectivity graph.")):
            sim.newEpisode(["line"], ["b"], [0], [0])
        sim.newEpisode(["line"], ["a"], [0], [0])
        nav = sim.getState()[0].navigableLocations
        assert [(l.viewpointId, l.ix) for l in nav] == [("a", 0), ("c", 2)]

    def test_unknown_scan_is_an_index_error_naming_scan_and_folder(self):
        sim = duet_sim(FIXTURES)
        with pytest.raises(IndexError, match=re.escape(
                f"MatterSim: unknown scanId: nope (no file nope_connectivity.json in {FIXTURES})")):
            sim.newEpisode(["nope"], [FIX_VP], [0], [0])

    def test_invalid_action_index(self):
        sim = duet_sim(FIXTURES, batch=2)
        sim.newEpisode([FIX_SCAN] * 2, [FIX_VP] * 2, [0, 0], [0, 0])
        n = len(sim.getState()[1].navigableLocations)
        with pytest.raises(ValueError, match=re.escape(
                f"MatterSim: Invalid action index: {n} in environment 1 of 2")):
            sim.makeAction([0, n], [0, 0], [0, 0])
        assert [s.step for s in sim.getState()] == [0, 0], "a refused action moves no agent"

    def test_actions_before_episodes(self):
        sim = MatterSim.Simulator()
        with pytest.raises(RuntimeError, match=re.escape(
                "MatterSim: newEpisode must be called before makeAction")):
            sim.makeAction([0], [0], [0])
        sim.setNavGraphPath(str(FIXTURES))
        sim.setRenderingEnabled(False)
        sim.initialize()
        with pytest.raises(ValueError, match=re.escape(
                "MatterSim: Invalid action index: 0 in environment 0 of 1")):
            sim.makeAction([0], [0], [0])

    def test_lists_shorter_than_the_batch(self):
        sim = duet_sim(FIXTURES, batch=2)
        with pytest.raises(IndexError, match="batch size 2"):
            sim.newEpisode([FIX_SCAN], [FIX_VP], [0], [0])
        sim.newEpisode([FIX_SCAN] * 2, [FIX_VP] * 2, [0, 0], [0, 0])
        with pytest.raises(IndexError, match="batch size 2"):
            sim.makeAction([0], [0, 0], [0, 0])

    def test_wrong_argument_types_are_type_errors(self):
        sim = duet_sim(FIXTURES)
        with pytest.raises(TypeError):
            sim.newEpisode([FIX_SCAN], [FIX_VP], ["north"], [0])


def raw_graph(connectivity, scan):
    raw = json.loads((connectivity / f"{scan}_connectivity.json").read_text())
    pos = np.array([[v["pose"][3], v["pose"][7], v["pose"][11]] for v in raw])
    return raw, pos


class TestAllScans:
    """Every view of every viewpoint of the 90 scans, DUET's camera."""

    def test_invariants_on_all_views(self, connectivity):
        scans = sorted(p.name[: -len("_connectivity.json")]
                       for p in connectivity.glob("*_connectivity.json"))
        assert len(scans) == 90
        sim = duet_sim(connectivity)
        cos_half = math.cos(math.radians(60) * 640 / 480 / 2)
        views = 0
        for scan in scans:
            raw, pos = raw_graph(connectivity, scan)
            for i, v in enumerate(raw):
                if not v["included"]:
                    continue
                for ix in range(36):
                    if ix == 0:
                        sim.newEpisode([scan], [v["image_id"]], [0], [math.radians(-30)])
                    elif ix % 12 == 0:
                        sim.makeAction([0], [1.0], [1.0])
                    else:
                        sim.makeAction([0], [1.0], [0])
                    s = sim.getState()[0]
                    nav = s.navigableLocations
                    assert nav[0].viewpointId == v["image_id"] and nav[0].ix == i
                    assert (nav[0].rel_heading, nav[0].rel_elevation, nav[0].rel_distance) == (0, 0, 0)
                    keys = [math.sqrt(l.rel_heading**2 + l.rel_elevation**2) for l in nav]
                    assert all(a <= b for a, b in zip(keys, keys[1:]))
                    got = {l.ix for l in nav[1:]}
                    cam = np.array([math.sin(s.heading), math.cos(s.heading)])
                    for j, w in enumerate(raw):
                        if j == i or not (v["unobstructed"][j] and w["included"]):
                            assert j not in got
                            continue
                        t = pos[j, :2] - pos[i, :2]
                        c = float(t @ cam / np.linalg.norm(t))
                        if abs(c - cos_half) > 1e-5:  # float32 decides the rest
                            assert (j in got) == (c >= cos_half), (scan, i, ix, j)
                    for l in nav[1:]:
                        h = s.heading + l.rel_heading
                        e = s.elevation + l.rel_elevation
                        d = l.rel_distance
                        target = pos[i] + d * np.array(
                            [math.sin(h) * math.cos(e), math.cos(h) * math.cos(e), math.sin(e)])
                        assert np.allclose(target, pos[l.ix], atol=1e-4), (scan, i, ix, l.ix)
                        assert l.viewpointId == raw[l.ix]["image_id"]
                    views += 1
        assert views == 380412

    def test_duet_candidate_table_equals_cosmo_env_candidates(self, connectivity):
        cli = os.environ.get("COSMO_CLI")
        if not cli:
            pytest.skip("needs COSMO_CLI (the cosmo binary) for `cosmo env candidates`")
        sim = duet_sim(connectivity)
        scans = sorted(p.name[: -len("_connectivity.json")]
                       for p in connectivity.glob("*_connectivity.json"))
        compared = 0
        for scan in scans:
            out = subprocess.run([cli, "env", "candidates", "--connectivity", str(connectivity),
                                  "--scan", scan, "--json"], check=True, capture_output=True, text=True)
            table = json.loads(out.stdout)
            for vp, rows in table.items():
                adj = duet_candidates(sim, scan, vp)
                mine = {r["viewpoint"]: r["view_index"] for r in rows}
                assert {k: a["pointId"] for k, a in adj.items()} == mine, (scan, vp)
                compared += 1
        assert compared == 10567

    def test_hamt_turning_reaches_every_candidate(self, connectivity):
        """HAMT's agent: tilt to the candidate's row, turn right until
        viewIndex == pointId, then move to navigableLocations[idx]."""
        sim = duet_sim(connectivity)
        rng = np.random.default_rng(0)
        scans = sorted(p.name[: -len("_connectivity.json")]
                       for p in connectivity.glob("*_connectivity.json"))
        moves = 0
        for scan in scans:
            raw, _ = raw_graph(connectivity, scan)
            included = [v["image_id"] for v in raw if v["included"]]
            for vp in included:
                adj = duet_candidates(sim, scan, vp)
                for nb, c in adj.items():
                    start = int(rng.integers(36))
                    sim.newEpisode([scan], [vp], [(start % 12) * math.radians(30)],
                                   [(start // 12 - 1) * math.radians(30)])
                    state = sim.getState()[0]
                    assert state.viewIndex == start
                    while state.viewIndex // 12 < c["pointId"] // 12:
                        sim.makeAction([0], [0], [1])
                    while state.viewIndex // 12 > c["pointId"] // 12:
                        sim.makeAction([0], [0], [-1])
                    while state.viewIndex != c["pointId"]:
                        sim.makeAction([0], [1], [0])
                    assert state.navigableLocations[c["idx"]].viewpointId == nb
                    sim.makeAction([c["idx"]], [0], [0])
                    assert state.location.viewpointId == nb
                    moves += 1
        assert moves > 40000  # every candidate of every viewpoint
