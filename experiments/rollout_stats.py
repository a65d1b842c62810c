#!/usr/bin/env python3
"""Fine-tuning's rollout statistics per variant of an experiment folder.

Reads every cell's log.jsonl (EXPERIMENT/<variant>/seed<N>/log.jsonl) and
prints a Markdown table: per variant and range of fine-tuning steps, the
mean over seeds (± std) of each seed's mean over its logged steps in the
range, for the fields fine-tuning logs (docs/training.md): tf_acc,
sample_acc, sample_entropy, sample_off_expert.

    python3 experiments/rollout_stats.py runs/exp/pretraining_text --seeds 1 2 3
"""

import argparse
import json
import math
import sys
from pathlib import Path

FIELDS = ["tf_acc", "sample_acc", "sample_entropy", "sample_off_expert"]


def step_range(text):
    lo, sep, hi = text.partition("-")
    try:
        lo, hi = int(lo), int(hi)
    except ValueError:
        lo = hi = None
    if not sep or lo is None or not 0 < lo <= hi:
        raise argparse.ArgumentTypeError(f"{text!r}: expected FIRST-LAST, e.g. 1-100")
    return lo, hi


def cell_means(log_path, fields, ranges):
    """{(field, range): mean over the cell's fine-tuning steps in range}."""
    sums = {}
    with open(log_path) as f:
        for n, line in enumerate(f, 1):
            try:
                rec = json.loads(line)
            except json.JSONDecodeError as e:
                raise SystemExit(f"{log_path}:{n}: not JSON ({e})")
            if rec.get("phase") != "finetune" or "loss" not in rec:
                continue
            for r in ranges:
                if not r[0] <= rec["step"] <= r[1]:
                    continue
                for k in fields:
                    # A NaN step is logged as null: it stays NaN in the mean.
                    v = rec.get(k, math.nan)
                    s = sums.setdefault((k, r), [0.0, 0])
                    s[0] += math.nan if v is None else v
                    s[1] += 1
    return {key: total / n for key, (total, n) in sums.items()}


def mean_std(xs):
    """Mean and sample std (0 for one value); NaN in, NaN out."""
    mean = sum(xs) / len(xs)
    if len(xs) < 2:
        return mean, 0.0
    return mean, math.sqrt(sum((x - mean) ** 2 for x in xs) / (len(xs) - 1))


def cell_logs(variant, seeds):
    """The variant's cells' logs, of the given seeds only (None: all)."""
    logs = sorted(variant.glob("seed*/log.jsonl"))
    if seeds is None:
        return logs
    return [p for p in logs if p.parent.name in {f"seed{s}" for s in seeds}]


def table(root, fields, ranges, seeds=None):
    root = Path(root)
    variants = sorted(p for p in root.iterdir() if p.is_dir() and cell_logs(p, seeds))
    if not variants:
        raise SystemExit(f"{root}: no <variant>/seed<N>/log.jsonl under it"
                         + ("" if seeds is None else f" for seeds {seeds}"))
    cols = [(k, r) for r in ranges for k in fields]
    head = ["variant", "seeds"] + [f"{k} {r[0]}–{r[1]}" for k, r in cols]
    lines = ["| " + " | ".join(head) + " |", "|---|" + "---:|" * (len(head) - 1)]
    for v in variants:
        cells = [cell_means(p, fields, ranges) for p in cell_logs(v, seeds)]
        row = [f"`{v.name}`", str(len(cells))]
        for c in cols:
            mean, sd = mean_std([m.get(c, math.nan) for m in cells])
            row.append(f"{mean:.3f} ± {sd:.3f}")
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("experiment", help="an experiment's folder (cosmo experiment's out_dir)")
    ap.add_argument("--steps", nargs="+", type=step_range, default=[(1, 100), (1001, 1700)],
                    metavar="FIRST-LAST", help="ranges of fine-tuning steps [default: 1-100 1001-1700]")
    ap.add_argument("--fields", nargs="+", default=FIELDS, help=f"log fields [default: {' '.join(FIELDS)}]")
    ap.add_argument("--seeds", nargs="+", type=int, metavar="N", help="only these seeds [default: all]")
    args = ap.parse_args(argv)
    print(table(args.experiment, args.fields, args.steps, args.seeds))


if __name__ == "__main__":
    sys.exit(main())
