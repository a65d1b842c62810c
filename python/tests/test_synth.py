"""cosmo.synth: a synthetic world written as `cosmo synth` writes it.

Oracles: the files themselves (counts, layout, synth.json); the CLI's output
for the same arguments, byte for byte (COSMO_CLI); and cosmo.score on
predictions that walk the ground truth.
"""

import json
import os
import re
import subprocess
from pathlib import Path

import pytest

import cosmo

SPLITS = ["train", "val_seen", "val_unseen", "test"]
VOCAB = Path(__file__).resolve().parents[2] / "tests" / "fixtures" / "bert" / "vocab.txt"
ARGS = dict(houses=3, seed=7, train_paths=2, unseen_paths=3)


def tree(folder):
    """Every file under `folder`, relative path -> bytes."""
    folder = Path(folder)
    return {p.relative_to(folder): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    return cosmo.synth(tmp_path_factory.mktemp("synth") / "world", **ARGS)


class TestSynth:
    def test_summary_matches_the_files(self, world):
        out = world["out"]
        assert isinstance(out, Path)
        conn = world["connectivity"]
        scans = (conn / "scans.txt").read_text().split()
        graphs = sorted(conn.glob("*_connectivity.json"))
        assert world["scans"] == len(scans) == len(graphs) == 3
        assert sorted(f"{s}_connectivity.json" for s in scans) == [g.name for g in graphs]
        assert world["viewpoints"] == sum(len(json.loads(g.read_text())) for g in graphs)
        assert world["bbox_files"] == len(list(world["bboxes"].glob("*.json"))) == world["viewpoints"]
        for task, folder in [("r2r", "R2R"), ("reverie", "REVERIE")]:
            for split in SPLITS:
                f = world["annotations"][task][split]
                assert f == out / folder / f"{folder}_{split}.json"
                assert world[task][split] == len(json.loads(f.read_text()))
        # One train house (train + val_seen paths), one val_unseen, one test house.
        assert world["r2r"]["train"] == 2 and world["r2r"]["val_unseen"] == 3
        assert world["features"] == {
            "views": out / "features" / "views.hdf5",
            "objects": out / "features" / "objects.hdf5",
        }
        assert all(p.is_file() for p in world["features"].values())
        config = json.loads((out / "synth.json").read_text())
        assert {k: config[k] for k in ARGS} == ARGS
        assert (config["feature_dim"], config["logit_dim"]) == (768, 1000)

    def test_scored_by_cosmo_score(self, world):
        for split in ["val_seen", "val_unseen"]:
            ann = world["annotations"]["r2r"][split]
            preds = [
                {"instr_id": f"{it['path_id']}_{j}", "trajectory": [[v, 0.0, 0.0] for v in it["path"]]}
                for it in json.loads(ann.read_text())
                for j in range(len(it["instructions"]))
            ]
            means = cosmo.score("r2r", world["connectivity"], ann, preds)
            assert (means["sr"], means["spl"], means["ne"]) == (100.0, 100.0, 0.0), split
        ann = world["annotations"]["reverie"]["val_unseen"]
        preds = [
            {"instr_id": f"{it['id']}_{j}", "trajectory": [[v] for v in it["path"]], "pred_objid": it["objId"]}
            for it in json.loads(ann.read_text())
            for j in range(len(it["instructions"]))
        ]
        means = cosmo.score("reverie", world["connectivity"], ann, preds, bboxes=world["bboxes"])
        assert (means["sr"], means["rgs"]) == (100.0, 100.0)

    def test_without_vocab_no_encodings(self, world):
        items = json.loads(world["annotations"]["r2r"]["train"].read_text())
        assert items and all("instr_encodings" not in it for it in items)

    def test_same_seed_same_files(self, world, tmp_path):
        again = cosmo.synth(tmp_path / "again", **ARGS)
        assert tree(again["out"]) == tree(world["out"])

    def test_equals_cli(self, tmp_path):
        exe = os.environ.get("COSMO_CLI")
        if not exe or not Path(exe).is_file():
            pytest.skip("needs COSMO_CLI (the cosmo binary) to compare with the CLI")
        cli_out = tmp_path / "cli"
        done = subprocess.run(
            [exe, "synth", "--out", str(cli_out), "--houses", "3", "--seed", "7",
             "--train-paths", "2", "--unseen-paths", "3", "--vocab", str(VOCAB)],
            capture_output=True, text=True, timeout=300,
        )
        assert done.returncode == 0, done.stderr
        mine = cosmo.synth(tmp_path / "py", vocab=VOCAB, **ARGS)
        assert tree(mine["out"]) == tree(cli_out)

    def test_augmented_paths_are_a_train_aug_split(self, world, tmp_path):
        # The same world plus train_aug: the other files unchanged, the CLI's
        # files byte for byte when COSMO_CLI is given.
        assert "train_aug" not in world["r2r"]
        aug = cosmo.synth(tmp_path / "aug", aug_paths=2, aug_houses=1, **ARGS)
        out = aug["out"]
        assert aug["scans"] == 4
        for task, folder in [("r2r", "R2R"), ("reverie", "REVERIE")]:
            f = aug["annotations"][task]["train_aug"]
            assert f == out / folder / f"{folder}_train_aug.json"
            items = json.loads(f.read_text())
            assert aug[task]["train_aug"] == len(items) > 0
            assert {s: aug[task][s] for s in SPLITS} == {s: world[task][s] for s in SPLITS}
        base, more = tree(world["out"]), tree(out)
        for folder in ["R2R", "REVERIE"]:
            for split in SPLITS:
                name = Path(folder) / f"{folder}_{split}.json"
                assert more[name] == base[name], name
        config = json.loads((out / "synth.json").read_text())
        assert (config["aug_paths"], config["aug_houses"]) == (2, 1)
        exe = os.environ.get("COSMO_CLI")
        if exe and Path(exe).is_file():
            cli_out = tmp_path / "cli"
            done = subprocess.run(
                [exe, "synth", "--out", str(cli_out), "--houses", "3", "--seed", "7",
                 "--train-paths", "2", "--unseen-paths", "3", "--aug-paths", "2",
                 "--aug-houses", "1", "--vocab", "/nonexistent"],
                capture_output=True, text=True, timeout=300,
            )
            assert done.returncode == 0, done.stderr
            assert tree(cli_out) == more
        with pytest.raises(ValueError, match="aug_houses=1 needs aug_paths > 0"):
            cosmo.synth(tmp_path / "bad", aug_houses=1, **ARGS)

    def test_empty_existing_folder_is_used(self, tmp_path):
        out = tmp_path / "empty"
        out.mkdir()
        w = cosmo.synth(out, houses=1, train_paths=1, unseen_paths=1)
        assert w["scans"] == 1 and (out / "synth.json").is_file()


class TestSynthRefusals:
    def test_used_folder_is_refused(self, tmp_path):
        out = tmp_path / "used"
        out.mkdir()
        (out / "notes.txt").write_text("mine")
        msg = f"[Errno 17] folder is not empty; pass force=True to write into it: '{out}'"
        with pytest.raises(FileExistsError, match=f"^{re.escape(msg)}$") as e:
            cosmo.synth(out, houses=1)
        assert (e.value.errno, e.value.filename) == (17, str(out))
        assert [p.name for p in out.iterdir()] == ["notes.txt"]

    def test_force_rewrites_in_place(self, tmp_path):
        out = tmp_path / "w"
        cosmo.synth(out, **ARGS)
        before = tree(out)
        (out / "R2R" / "R2R_train.json").write_text("[]")
        (out / "notes.txt").write_text("mine")
        with pytest.raises(FileExistsError):
            cosmo.synth(out, **ARGS)
        cosmo.synth(out, force=True, **ARGS)
        after = tree(out)
        assert after.pop(Path("notes.txt")) == b"mine"
        assert after == before

    def test_file_is_refused(self, tmp_path):
        out = tmp_path / "file"
        out.write_text("x")
        msg = f"[Errno 20] exists and is not a folder: '{out}'"
        with pytest.raises(NotADirectoryError, match=f"^{re.escape(msg)}$") as e:
            cosmo.synth(out, houses=1, force=True)
        assert e.value.filename == str(out)

    def test_feature_width_files_cannot_hold(self, tmp_path):
        msg = (
            "feature_dim=512, logit_dim=1000: feature files hold 768 columns, "
            "optionally followed by 1000 logits (logit_dim 1000 or 0)"
        )
        with pytest.raises(ValueError, match=re.escape(msg)):
            cosmo.synth(tmp_path / "w", houses=1, feature_dim=512)
        assert not (tmp_path / "w").exists()

    def test_missing_vocab(self, tmp_path):
        vocab = tmp_path / "vocab.txt"
        with pytest.raises(FileNotFoundError, match=re.escape(str(vocab))) as e:
            cosmo.synth(tmp_path / "w", houses=1, vocab=vocab)
        assert e.value.filename == str(vocab)
        assert not (tmp_path / "w").exists()
