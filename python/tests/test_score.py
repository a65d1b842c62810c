"""cosmo.score: the R2R / REVERIE evaluator.

Oracles: the real shortest-path agent scores SR = SPL = 100 (shared/data
README); the CLI's `cosmo score --json` / `--per-item` output (COSMO_CLI);
predictions built from a synthetic world's ground truth, whose metrics follow
from the annotation file alone.
"""

import json
import os
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest

import cosmo

R2R_KEYS = {"ne", "oe", "sr", "osr", "spl", "ndtw", "sdtw", "cls", "tl", "steps"}
REVERIE_KEYS = {"sr", "osr", "spl", "rgs", "rgspl", "tl", "steps"}
CLI_REASON = "needs COSMO_CLI (the cosmo binary) to compare with the CLI"


def gt_preds(annotation_file, task, obj=True):
    """One prediction per instruction that walks the ground-truth path."""
    preds = []
    for item in json.loads(Path(annotation_file).read_text()):
        base = item["path_id"] if task == "r2r" else item["id"]
        for j in range(len(item["instructions"])):
            p = {
                "instr_id": f"{base}_{j}",
                "trajectory": [[vp, 0.0, 0.0] for vp in item["path"]],
            }
            if task == "reverie" and obj:
                p["predObjId"] = item["objId"]
            preds.append(p)
    return preds


@pytest.fixture(scope="module")
def cli():
    exe = os.environ.get("COSMO_CLI")
    if not exe or not Path(exe).is_file():
        pytest.skip(CLI_REASON)
    return exe


def run_cli(exe, *args):
    done = subprocess.run(
        [exe, "score", *map(str, args)], capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    return done.stdout


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """A small synthetic world: one train, one val_unseen, one test house."""
    return cosmo.synth(
        tmp_path_factory.mktemp("score") / "world",
        houses=3,
        seed=7,
        train_paths=2,
        unseen_paths=3,
    )


def r2r_args(world, split="val_unseen"):
    return ("r2r", world["connectivity"], world["annotations"]["r2r"][split])


@pytest.fixture
def files(data, connectivity):
    """The real val_unseen annotations and shortest-path predictions."""
    return (
        connectivity,
        data / "R2R" / "R2R_val_unseen.json",
        data / "R2R" / "val_unseen_shortest_agent.json",
    )


class TestScoreRealR2R:
    def test_shortest_agent_scores_100(self, files):
        means = cosmo.score("r2r", *files)
        assert set(means) == R2R_KEYS
        assert means["sr"] == 100.0
        assert means["spl"] == 100.0
        assert means["osr"] == 100.0
        assert means["ne"] == 0.0

    def test_equals_cli_json(self, files, cli):
        conn, ann, preds = files
        out = run_cli(
            cli, "--task", "r2r", "--connectivity", conn,
            "--annotations", ann, "--preds", preds, "--json",
        )
        assert cosmo.score("r2r", conn, ann, preds) == json.loads(out)

    def test_per_item_equals_cli_per_item(self, files, cli, tmp_path):
        conn, ann, preds = files
        rows_file = tmp_path / "rows.jsonl"
        run_cli(
            cli, "--task", "r2r", "--connectivity", conn, "--annotations", ann,
            "--preds", preds, "--per-item", rows_file,
        )
        want = [json.loads(line) for line in rows_file.read_text().splitlines()]
        means, rows = cosmo.score("r2r", conn, ann, preds, per_item=True)
        assert rows == want
        assert means == cosmo.score("r2r", conn, ann, preds)

    def test_per_item_rows_follow_the_predictions(self, files):
        conn, ann, preds = files
        listed = json.loads(preds.read_text())
        _, rows = cosmo.score("r2r", conn, ann, preds, per_item=True)
        assert [r["instr_id"] for r in rows] == [p["instr_id"] for p in listed]
        assert len(rows) == 2349
        assert all(set(r) == R2R_KEYS | {"instr_id"} for r in rows)
        assert all(r["sr"] == 1.0 and r["spl"] == 1.0 for r in rows)

    def test_list_equals_file(self, files):
        conn, ann, preds = files
        listed = json.loads(preds.read_text())
        assert cosmo.score("r2r", conn, ann, listed) == cosmo.score("r2r", conn, ann, preds)

    def test_str_paths_equal_pathlib(self, files):
        assert cosmo.score("R2R", *map(str, files)) == cosmo.score("r2r", *files)


class TestScoreRealReverie:
    def test_ground_truth_paths_equal_cli(self, data, connectivity, cli, tmp_path):
        ann = data / "REVERIE" / "REVERIE_val_unseen.json"
        bboxes = data / "REVERIE" / "BBox"
        preds = tmp_path / "preds.json"
        preds.write_text(json.dumps(gt_preds(ann, "reverie")))
        means = cosmo.score("reverie", connectivity, ann, preds, bboxes=bboxes)
        out = run_cli(
            cli, "--task", "reverie", "--connectivity", connectivity,
            "--annotations", ann, "--bboxes", bboxes, "--preds", preds, "--json",
        )
        assert means == json.loads(out)
        assert set(means) == REVERIE_KEYS
        assert (means["sr"], means["rgs"], means["spl"]) == (100.0, 100.0, 100.0)


class TestScoreSynthetic:
    def test_ground_truth_walk(self, world):
        ann = world["annotations"]["r2r"]["val_unseen"]
        items = json.loads(ann.read_text())
        means, rows = cosmo.score(*r2r_args(world), gt_preds(ann, "r2r"), per_item=True)
        assert (means["sr"], means["spl"], means["ndtw"], means["ne"]) == (100.0, 100.0, 100.0, 0.0)
        # One row per instruction; each walks len(path) - 1 edges, `distance` metres.
        per_path = {it["path_id"]: it for it in items}
        assert len(rows) == sum(len(it["instructions"]) for it in items)
        for r in rows:
            it = per_path[int(r["instr_id"].split("_")[0])]
            assert r["steps"] == len(it["path"]) - 1
            assert r["tl"] == pytest.approx(it["distance"], abs=0.01)

    def test_staying_put_fails_every_item(self, world):
        ann = world["annotations"]["r2r"]["val_unseen"]
        preds = gt_preds(ann, "r2r")
        for p in preds:
            p["trajectory"] = p["trajectory"][:1]
        items = json.loads(ann.read_text())
        means = cosmo.score(*r2r_args(world), preds)
        assert min(it["distance"] for it in items) > 3.0  # so no start is a success
        assert (means["sr"], means["osr"], means["tl"], means["steps"]) == (0.0, 0.0, 0.0, 0.0)
        # The start's distance to the goal is the (shortest) path length.
        weights = [len(it["instructions"]) for it in items]
        mean_distance = np.average([it["distance"] for it in items], weights=weights)
        assert means["ne"] == pytest.approx(mean_distance, abs=0.01)

    def test_duet_format_equals_official(self, world):
        ann = world["annotations"]["r2r"]["val_unseen"]
        official = gt_preds(ann, "r2r")
        duet = [
            {"instr_id": p["instr_id"], "trajectory": [[s[0]] for s in p["trajectory"]]}
            for p in official
        ]
        assert cosmo.score(*r2r_args(world), duet, per_item=True) == cosmo.score(
            *r2r_args(world), official, per_item=True
        )

    def test_numpy_values_and_tuples_are_read(self, world):
        ann = world["annotations"]["r2r"]["val_unseen"]
        plain = gt_preds(ann, "r2r")
        mixed = [
            {
                "instr_id": p["instr_id"],
                "trajectory": tuple((s[0], np.float32(0.5), np.float64(0.0)) for s in p["trajectory"]),
            }
            for p in plain
        ]
        assert cosmo.score(*r2r_args(world), mixed) == cosmo.score(*r2r_args(world), plain)

    def test_file_equals_list(self, world, tmp_path):
        preds = gt_preds(world["annotations"]["r2r"]["val_unseen"], "r2r")
        f = tmp_path / "preds.json"
        f.write_text(json.dumps(preds))
        assert cosmo.score(*r2r_args(world), f) == cosmo.score(*r2r_args(world), preds)

    def test_missing_items_warn(self, world):
        preds = gt_preds(world["annotations"]["r2r"]["val_unseen"], "r2r")
        msg = (
            f"1 of {len(preds)} ground-truth instr_ids have no prediction; "
            f"means are over the {len(preds) - 1} predicted items"
        )
        with pytest.warns(UserWarning, match=re.escape(msg)):
            means = cosmo.score(*r2r_args(world), preds[1:])
        assert means["sr"] == 100.0


    def test_reverie_grounding(self, world):
        ann = world["annotations"]["reverie"]["val_unseen"]
        args = ("Reverie", world["connectivity"], ann)
        right = cosmo.score(*args, gt_preds(ann, "reverie"), bboxes=world["bboxes"])
        assert set(right) == REVERIE_KEYS
        assert (right["sr"], right["rgs"], right["rgspl"]) == (100.0, 100.0, 100.0)
        wrong = gt_preds(ann, "reverie")
        for p in wrong:
            p["predObjId"] = -1
        wrong = cosmo.score(*args, wrong, bboxes=world["bboxes"])
        assert (wrong["sr"], wrong["rgs"], wrong["rgspl"]) == (100.0, 0.0, 0.0)


class TestScoreErrors:
    def test_unknown_task(self, world):
        with pytest.raises(ValueError, match=re.escape('task must be "r2r" or "reverie", got "rxr"')):
            cosmo.score("rxr", world["connectivity"], world["annotations"]["r2r"]["val_unseen"], [])

    def test_an_empty_prediction_list_is_refused_not_nan(self, world):
        with pytest.raises(cosmo.DataError, match=re.escape("<preds list>: no predictions to score")):
            cosmo.score("r2r", world["connectivity"], world["annotations"]["r2r"]["val_unseen"], [])

    def test_reverie_needs_bboxes(self, world):
        msg = 'task "reverie" needs bboxes (a BBox directory or BBoxes.json)'
        with pytest.raises(ValueError, match=re.escape(msg)):
            cosmo.score("reverie", world["connectivity"], world["annotations"]["reverie"]["val_unseen"], [])

    def test_preds_of_the_wrong_type(self, world):
        msg = "preds must be a path (str or os.PathLike) or a list of prediction dicts, got int"
        with pytest.raises(TypeError, match=re.escape(msg)):
            cosmo.score(*r2r_args(world), 3)

    def test_value_that_is_not_json(self, world):
        msg = "preds[0]: cannot read a set as JSON (expected dict, list, str, int, float, bool or None)"
        with pytest.raises(TypeError, match=re.escape(msg)):
            cosmo.score(*r2r_args(world), [{"instr_id": "1_0", "trajectory": {"a"}}])

    def test_unscorable_predictions_are_listed(self, world):
        ann = world["annotations"]["r2r"]["val_unseen"]
        preds = gt_preds(ann, "r2r")
        first = preds[0]
        start, second = first["trajectory"][0][0], first["trajectory"][1][0]
        first["trajectory"] = first["trajectory"][1:]
        preds[1]["instr_id"] = "nope_0"
        msg = (
            f"2 of {len(preds)} predictions in <preds list> could not be scored:\n"
            f"  {first['instr_id']}: trajectory starts at {second} but the episode starts at {start}\n"
            f"  nope_0: unknown instr_id (not in {ann})"
        )
        with pytest.raises(cosmo.DataError, match=f"^{re.escape(msg)}$") as e:
            cosmo.score(*r2r_args(world), preds)
        assert (e.value.path, e.value.key) == ("<preds list>", first["instr_id"])

    def test_many_errors_are_counted(self, world, tmp_path):
        preds = [{"instr_id": f"x_{k}", "trajectory": [["a", 0, 0]]} for k in range(7)]
        f = tmp_path / "bad.json"
        f.write_text(json.dumps(preds))
        with pytest.raises(cosmo.DataError) as e:
            cosmo.score(*r2r_args(world), f)
        lines = str(e.value).splitlines()
        assert lines[0] == f"7 of 7 predictions in {f} could not be scored:"
        assert len(lines) == 7 and lines[-1] == "  ... and 2 more"
        assert (e.value.path, e.value.key) == (str(f), "x_0")

    def test_malformed_prediction(self, world):
        msg = "<preds list>: 5_0 field trajectory: expected an array"
        with pytest.raises(cosmo.DataError, match=re.escape(msg)) as e:
            cosmo.score(*r2r_args(world), [{"instr_id": "5_0"}])
        assert (e.value.path, e.value.key) == ("<preds list>", "5_0 field trajectory")

    def test_invalid_json_file(self, world, tmp_path):
        f = tmp_path / "preds.json"
        f.write_text("[{")
        with pytest.raises(cosmo.DataError, match=f"^{re.escape(f'{f}: invalid JSON at `[0]`: EOF')}") as e:
            cosmo.score(*r2r_args(world), f)
        assert (e.value.path, e.value.key) == (str(f), "[0]")

    def test_missing_prediction_file(self, world, tmp_path):
        f = tmp_path / "absent.json"
        with pytest.raises(FileNotFoundError, match=re.escape(str(f))) as e:
            cosmo.score(*r2r_args(world), f)
        assert e.value.filename == str(f)

    def test_missing_annotation_file(self, world, tmp_path):
        f = tmp_path / "R2R_nothing.json"
        with pytest.raises(FileNotFoundError) as e:
            cosmo.score("r2r", world["connectivity"], f, [])
        assert e.value.filename == str(f)
