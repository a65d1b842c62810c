"""cosmo (Rust, burn-flex) against the PyTorch eager implementation of the same
network (cosmo_torch.py), in one run on one machine:

1. `cosmo bench --out DIR --json` writes the random weights, the bench
   inputs and Rust's outputs, then times the Rust side;
2. the same weights and inputs run here; outputs (text encoding, fused /
   global / local scores at batch 1 and 8) and the training loss and
   gradients must match Rust's to 1e-4;
3. the PyTorch side is timed the same way (medians, fresh episode state per
   navigation-step repeat, outside the timed region) and the ratio table is
   printed.

Run from the repository root after `cargo build --release -p cosmo-cli`:
    python3 bench/torch/compare.py [--threads 2] [--reps 20] [--train-reps 3]

On a GPU: `--device cuda` runs PyTorch there, and `--cosmo-device vulkan`
runs cosmo there (a binary built with `--features gpu`), or
`--cosmo-device torch:cuda` (built with `--features torch`), see docs/gpu.md.
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from cosmo_torch import load  # noqa: E402

TOL = 1e-4


def sync():
    # CUDA kernels run asynchronously: a time ends when the device is done.
    if torch.cuda.is_available() and torch.tensor(0).is_cuda:
        torch.cuda.synchronize()


def median_ms(reps, setup, f):
    f(setup())
    sync()
    ts = []
    for _ in range(max(reps, 1)):
        s = setup()
        sync()
        t0 = time.perf_counter()
        f(s)
        sync()
        ts.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(ts)


def max_diff(a, b):
    a = torch.as_tensor(a, dtype=torch.float64).flatten()
    b = torch.as_tensor(b, dtype=torch.float64).flatten()
    assert a.shape == b.shape, (a.shape, b.shape)
    return (a - b).abs().max().item()


def nav_state(model, inp):
    ep = model.begin_episode(inp["text"])
    for r, node, vec in inp["history"]:
        ep["nodes"][(r, node)] = torch.tensor(vec)
    return ep


def check(model, train_model, inputs, ref):
    worst = {}
    with torch.inference_mode():
        for b in (1, 8):
            inp, want = inputs["nav"][f"b{b}"], ref[f"nav_b{b}"]
            ep = nav_state(model, inp)
            out = model.step(ep, inp["pano"], inp["map"])
            worst[f"text b{b}"] = max_diff(ep["text"], want["text"])
            for k in ("fused", "global", "local"):
                worst[f"{k} b{b}"] = max_diff(out[k], want[k])
    tr = inputs["train"]
    steps = [(s["pano"], s["map"]) for s in tr["steps"]]
    loss = train_model.episode_loss(tr["text"], steps, tr["targets"])
    loss.backward()
    worst["train loss b8"] = abs(loss.item() - ref["train_b8"]["loss"])
    for name, g in ref["train_b8"]["grads"].items():
        worst[f"grad {name}"] = max_diff(train_model.p[name].grad, g)
    for k, v in worst.items():
        print(f"  {k:<44} max |diff| {v:.2e}")
    bad = [k for k, v in worst.items() if not v <= TOL]
    if bad:
        raise SystemExit(f"outputs differ beyond {TOL}: {bad}")
    print(f"  all outputs and gradients equal to {TOL}")


def torch_times(model, train_model, inputs, reps, train_reps):
    tr = inputs["train"]
    steps = [(s["pano"], s["map"]) for s in tr["steps"]]
    res = {}
    with torch.inference_mode():
        for b in (1, 8):
            inp = inputs["nav"][f"b{b}"]
            res[f"text_encode_ms_b{b}"] = median_ms((reps + 1) // 2, lambda: None,
                                                    lambda _: model.begin_episode(inp["text"]))
            res[f"nav_step_ms_b{b}"] = median_ms(reps, lambda: nav_state(model, inp),
                                                 lambda ep: model.step(ep, inp["pano"], inp["map"]))
    params = list(train_model.p.values())
    # burn's AdamWConfig defaults: betas (0.9, 0.999), eps 1e-5, weight decay 1e-4.
    opt = torch.optim.AdamW(params, lr=1e-5, betas=(0.9, 0.999), eps=1e-5, weight_decay=1e-4)

    def train_step(_):
        opt.zero_grad(set_to_none=True)
        train_model.episode_loss(tr["text"], steps, tr["targets"]).backward()
        opt.step()

    res["train_step_ms_b8"] = median_ms(train_reps, lambda: None, train_step)
    return res


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--cosmo", default="target/release/cosmo")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--reps", type=int, default=20)
    ap.add_argument("--train-reps", type=int, default=3)
    ap.add_argument("--dir", default=None, help="export folder (default: a temporary one)")
    ap.add_argument("--device", default="cpu", help="PyTorch's device (cpu, cuda, cuda:1, ...)")
    ap.add_argument("--cosmo-device", default="cpu", help="cosmo's --device (cpu, vulkan, torch:cuda, ...)")
    a = ap.parse_args()
    # Every tensor cosmo_torch.py makes (inputs, masks, weights) goes there.
    torch.set_default_device(a.device)
    out = a.dir or tempfile.mkdtemp(prefix="cosmo_bench_")
    env = dict(os.environ, RAYON_NUM_THREADS=str(a.threads))
    print(f"rust: {a.cosmo} bench --out {out} (RAYON_NUM_THREADS={a.threads})", flush=True)
    proc = subprocess.run(
        [a.cosmo, "bench", "--json", "--out", out, "--reps", str(a.reps), "--train-reps", str(a.train_reps),
         "--device", a.cosmo_device],
        env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"cosmo bench failed:\n{proc.stderr}")
    rust = json.loads(proc.stdout.strip().splitlines()[-1])

    torch.set_num_threads(a.threads)
    with open(os.path.join(out, "inputs.json")) as f:
        inputs = json.load(f)
    with open(os.path.join(out, "reference.json")) as f:
        ref = json.load(f)
    cfg = inputs["config"]
    weights = os.path.join(out, "weights.safetensors")
    model = load(weights, cfg, device=a.device)
    train_model = load(weights, cfg, requires_grad=True, device=a.device)
    print("same function (Rust export vs PyTorch):")
    check(model, train_model, inputs, ref)
    tt = torch_times(model, train_model, inputs, a.reps, a.train_reps)

    print(f"\nmedians in ms; cosmo {rust['backend']} {rust['threads']} threads, "
          f"PyTorch {torch.__version__} eager on {a.device}, {torch.get_num_threads()} threads")
    print(f"{'':<34}{'cosmo':>10}{'PyTorch':>10}{'speed-up':>10}")
    rows = [("text encoding, batch 1", "text_encode_ms_b1"), ("text encoding, batch 8", "text_encode_ms_b8"),
            ("navigation step, batch 1", "nav_step_ms_b1"), ("navigation step, batch 8", "nav_step_ms_b8"),
            ("training step, batch 8 (6 steps)", "train_step_ms_b8")]
    for name, k in rows:
        print(f"{name:<34}{rust[k]:>10.2f}{tt[k]:>10.2f}{tt[k] / rust[k]:>9.2f}x")
    print(json.dumps({"cosmo": rust, "torch": dict(tt, threads=torch.get_num_threads(), version=torch.__version__,
                                                  device=a.device)}))


if __name__ == "__main__":
    main()
