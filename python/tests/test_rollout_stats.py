"""experiments/rollout_stats.py: the table's means are those of the cells'
logs, computed here by hand."""

import importlib.util
import json
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "experiments" / "rollout_stats.py"
spec = importlib.util.spec_from_file_location("rollout_stats", SCRIPT)
rollout_stats = importlib.util.module_from_spec(spec)
spec.loader.exec_module(rollout_stats)


def write_log(path, records):
    path.parent.mkdir(parents=True)
    path.write_text("".join(json.dumps(r) + "\n" for r in records))


def step(n, acc, **more):
    return {"phase": "finetune", "step": n, "loss": 1.0, "tf_acc": acc, **more}


def rows(text):
    return [[c.strip() for c in line.strip("|").split("|")] for line in text.splitlines()[2:]]


def test_means_over_steps_then_over_seeds(tmp_path):
    # Seed 1: steps 1, 2 in range 1-2 (mean 0.3), step 3 in 3-9 (0.9);
    # seed 2: 0.5 and 0.7. Pretraining and validation records do not count.
    write_log(tmp_path / "a" / "seed1" / "log.jsonl", [
        {"phase": "pretrain", "step": 1, "loss": 2.0, "tf_acc": 0.0},
        step(1, 0.2), step(2, 0.4), step(3, 0.9),
        {"phase": "finetune", "step": 3, "eval": True, "tf_acc": 0.0},
    ])
    write_log(tmp_path / "a" / "seed2" / "log.jsonl", [step(1, 0.5), step(5, 0.7)])
    text = rollout_stats.table(tmp_path, ["tf_acc"], [(1, 2), (3, 9)])
    assert text.splitlines()[0] == "| variant | seeds | tf_acc 1–2 | tf_acc 3–9 |"
    # Means 0.4 and 0.8; stds |0.3 - 0.5| / sqrt 2 and |0.9 - 0.7| / sqrt 2.
    assert rows(text) == [["`a`", "2", "0.400 ± 0.141", "0.800 ± 0.141"]]
    text = rollout_stats.table(tmp_path, ["tf_acc"], [(1, 2), (3, 9)], seeds=[2])
    assert rows(text) == [["`a`", "1", "0.500 ± 0.000", "0.700 ± 0.000"]]
    with pytest.raises(SystemExit, match=r"for seeds \[7\]"):
        rollout_stats.table(tmp_path, ["tf_acc"], [(1, 2)], seeds=[7])


def test_a_nan_step_or_a_missing_range_stays_nan(tmp_path):
    write_log(tmp_path / "a" / "seed1" / "log.jsonl", [step(1, None), step(2, 0.5)])
    write_log(tmp_path / "b" / "seed1" / "log.jsonl", [step(1, 0.5)])
    text = rollout_stats.table(tmp_path, ["tf_acc"], [(1, 2), (3, 4)])
    assert rows(text) == [
        ["`a`", "1", "nan ± 0.000", "nan ± 0.000"],
        ["`b`", "1", "0.500 ± 0.000", "nan ± 0.000"],
    ]


def test_bad_input_is_refused_naming_it(tmp_path, capsys):
    with pytest.raises(SystemExit, match="no <variant>/seed<N>/log.jsonl"):
        rollout_stats.table(tmp_path, ["tf_acc"], [(1, 2)])
    (tmp_path / "a" / "seed1").mkdir(parents=True)
    (tmp_path / "a" / "seed1" / "log.jsonl").write_text("{oops\n")
    with pytest.raises(SystemExit, match=r"seed1/log.jsonl:1: not JSON"):
        rollout_stats.table(tmp_path, ["tf_acc"], [(1, 2)])
    with pytest.raises(SystemExit):
        rollout_stats.main([str(tmp_path), "--steps", "9-3"])
    assert "'9-3': expected FIRST-LAST" in capsys.readouterr().err
