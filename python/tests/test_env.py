"""cosmo.Env: the batched environment against independent oracles: the
standard evaluator (an expert loop scores SR 100), `cosmo env candidates
--json` (observed candidates), the annotation files read in Python
(episode ids and order), and the map's own geometry. Most tests run on the
offline fixtures (4 real scans, subsets of R2R and REVERIE val_unseen);
the whole of R2R val_unseen needs COSMO_DATA."""

import json
import math
import os
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest

import cosmo

CLI_REASON = "needs COSMO_CLI (the cosmo binary, target/release/cosmo)"
FIXTURES = Path(__file__).resolve().parents[2] / "tests" / "fixtures"
CONNECTIVITY = FIXTURES / "connectivity"
R2R_SUBSET = FIXTURES / "r2r" / "R2R_val_unseen_subset.json"
REVERIE_SUBSET = FIXTURES / "nav_reverie" / "REVERIE_val_unseen_subset.json"
BBOX = FIXTURES / "nav_reverie" / "BBox"


def cli():
    path = os.environ.get("COSMO_CLI")
    if not path:
        pytest.skip(CLI_REASON)
    return path


def instr_ids_of(annotations, key="path_id"):
    """The instruction ids of an annotation file, in file order."""
    with open(annotations) as f:
        items = json.load(f)
    return [f"{it[key]}_{j}" for it in items for j in range(len(it["instructions"]))]


def run_expert(env, batch_size):
    """Runs every episode of `env` with the expert."""
    for _ in range(0, len(env), batch_size):
        env.reset(batch_size=batch_size)
        while not env.done.all():
            env.step(env.expert_actions())


@pytest.fixture()
def env():
    return cosmo.Env(CONNECTIVITY, R2R_SUBSET, batch_size=4)


def expert_scores(connectivity, annotations, tmp_path, batch_size):
    env = cosmo.Env(connectivity, annotations)
    run_expert(env, batch_size)
    assert [p["instr_id"] for p in env.predictions()] == instr_ids_of(annotations)
    out = tmp_path / "expert.json"
    env.write_predictions(out)
    return cosmo.score("r2r", connectivity, annotations, str(out))


class TestExpert:
    def test_expert_loop_scores_sr_100(self, tmp_path):
        means = expert_scores(CONNECTIVITY, R2R_SUBSET, tmp_path, 64)
        assert (means["sr"], means["osr"], means["ne"]) == (100.0, 100.0, 0.0)

    def test_expert_loop_on_all_of_val_unseen_scores_sr_100(self, data, tmp_path):
        means = expert_scores(data / "matterport" / "connectivity",
                              data / "R2R" / "R2R_val_unseen.json", tmp_path, 512)
        assert (means["sr"], means["osr"], means["ne"]) == (100.0, 100.0, 0.0)

    def test_reverie_expert_ends_where_the_target_is_visible(self):
        env = cosmo.Env(CONNECTIVITY, REVERIE_SUBSET, task="reverie", bboxes=BBOX)
        assert len(env) == len(instr_ids_of(REVERIE_SUBSET, key="id"))
        run_expert(env, len(env))
        means = cosmo.score("reverie", CONNECTIVITY, REVERIE_SUBSET, env.predictions(), bboxes=BBOX)
        assert means["sr"] == 100.0
        # Without the boxes the expert heads for the annotated path's end.
        env = cosmo.Env(CONNECTIVITY, REVERIE_SUBSET, task="reverie")
        run_expert(env, len(env))
        with open(REVERIE_SUBSET) as f:
            ends = {f"{it['id']}_{j}": it["path"][-1] for it in json.load(f)
                    for j in range(len(it["instructions"]))}
        assert {p["instr_id"]: p["trajectory"][-1][0] for p in env.predictions()} == ends

    def test_expert_actions_are_int64_per_agent_and_stop_once_done(self, env):
        env.reset()
        a = env.expert_actions()
        assert a.dtype == np.int64 and a.shape == (4,)
        env.step([-1] * 4)
        assert env.done.all()
        assert env.expert_actions().tolist() == [-1] * 4

    def test_an_episode_without_goals_has_no_expert(self):
        env = cosmo.Env.from_specs(
            CONNECTIVITY,
            [{"instr_id": "x", "scan": "8194nk5LbLH", "start": first_vp("8194nk5LbLH"), "heading": 0.0}],
        )
        env.reset()
        with pytest.raises(ValueError, match=re.escape("episode 0 (x): no goals")):
            env.expert_actions()


def first_vp(scan):
    with open(CONNECTIVITY / f"{scan}_connectivity.json") as f:
        return next(v["image_id"] for v in json.load(f) if v["included"])


class TestObservations:
    def test_candidates_equal_cosmo_env_candidates(self):
        env = cosmo.Env(CONNECTIVITY, R2R_SUBSET)
        scan = env.reset(episodes=[0])[0]["scan"]
        out = subprocess.run(
            [cli(), "env", "candidates", "--connectivity", str(CONNECTIVITY), "--scan", scan, "--json"],
            check=True, capture_output=True, text=True,
        ).stdout
        oracle = json.loads(out)
        with open(R2R_SUBSET) as f:
            ids = [f"{it['path_id']}_{j}" for it in json.load(f) if it["scan"] == scan
                   for j in range(len(it["instructions"]))][:20]
        obs = env.reset(ids)
        seen = 0
        while True:
            for o in obs:
                rows = oracle[o["viewpoint"]]
                c = o["candidates"]
                assert c["viewpoint"] == [r["viewpoint"] for r in rows]
                assert c["view_index"].tolist() == [r["view_index"] for r in rows]
                for key in ("heading", "elevation", "distance"):
                    assert c[key].tolist() == [r[key] for r in rows], key
                seen += 1
            if env.done.all():
                break
            obs = env.step(env.expert_actions())
        assert seen > len(ids)

    def test_dtypes_and_shapes(self, env):
        obs = env.reset()
        assert len(obs) == 4
        for o in obs:
            assert isinstance(o["viewpoint"], str) and isinstance(o["instruction"], str)
            assert o["step"] == 0 and o["done"] is False and o["elevation"] == 0.0
            assert o["view_index"] == round(o["heading"] % (2 * math.pi) / (math.pi / 6)) % 12 + 12
            c, m = o["candidates"], o["map"]
            k = len(c["viewpoint"])
            assert k > 0
            assert c["node"].dtype == np.int64 and c["view_index"].dtype == np.int64
            for key in ("heading", "elevation", "distance"):
                assert c[key].dtype == np.float64 and c[key].shape == (k,)
            g = len(m["viewpoint"])
            assert g == k + 1  # the start and its neighbours
            assert m["visited"].dtype == np.bool_ and m["visited"].shape == (g,)
            assert (m["ghost"] == ~m["visited"]).all()
            assert m["step"].dtype == np.int64 and m["step"].tolist() == [1] + [0] * k
            assert m["distance"].dtype == np.float32 and m["distance"].shape == (g, g)
            assert m["current"] == 0 and m["viewpoint"][0] == o["viewpoint"]

    def test_map_nodes_and_distances_agree_with_the_candidates(self, env):
        obs = env.reset()
        for _ in range(3):
            for o in obs:
                c, m = o["candidates"], o["map"]
                d = m["distance"]
                assert [m["viewpoint"][n] for n in c["node"]] == c["viewpoint"]
                # Edges are straight lines, so a neighbour is its own shortest path.
                np.testing.assert_allclose(d[m["current"], c["node"]], c["distance"], rtol=1e-6)
                np.testing.assert_array_equal(d, d.T)
                assert (np.diag(d) == 0).all() and np.isfinite(d).all()
                assert m["visited"][m["current"]]
            obs = env.step(env.expert_actions())

    def test_moving_records_the_map_path_and_faces_along_the_last_edge(self, env):
        o = env.reset()[0]
        k = int(np.argmax(o["candidates"]["distance"]))
        node = int(o["candidates"]["node"][k])
        o2 = env.step([node, -1, -1, -1])[0]
        assert o2["viewpoint"] == o["candidates"]["viewpoint"][k]
        assert o2["step"] == 1 and o2["map"]["visited"][node] and o2["map"]["current"] == node
        assert o2["heading"] == pytest.approx(o["candidates"]["heading"][k])
        traj = env.trajectories()[0]["trajectory"]
        assert traj[0] == [o["viewpoint"], o["heading"], 0.0]
        assert traj[-1][0] == o2["viewpoint"] and len(traj) == 2
        # Back to the start: a visited node, reached along the map.
        o3 = env.step([0, -1, -1, -1])[0]
        assert o3["viewpoint"] == o["viewpoint"] and o3["step"] == 2


class TestActions:
    def test_bad_actions_raise_value_error_naming_the_episode_and_the_action(self, env):
        obs = env.reset()
        ids = env.instr_ids
        g = len(obs[1]["map"]["viewpoint"])
        for bad, shown in [(g, str(g)), (0, "0"), (-2, "-2"), (1.5, "1.5"), ("1", "'1'"), (True, "True")]:
            with pytest.raises(ValueError, match=re.escape(f"episode 1 ({ids[1]}): action {shown}:")):
                env.step([-1, bad, -1, -1])
        # Nothing was applied.
        assert [o["step"] for o in env.observe()] == [0] * 4 and not env.done.any()
        with pytest.raises(ValueError, match="expected 4 actions .* got 3"):
            env.step([-1, -1, -1])

    def test_numpy_actions_none_and_stop_are_accepted(self, env):
        env.reset()
        env.step(np.array([-1, -1, -1, -1], dtype=np.int64))
        assert env.done.all()
        env.reset()
        env.step([None] * 4)
        assert env.done.all()
        # A finished agent's action is ignored.
        env.step([12345] * 4)
        assert all(len(t["trajectory"]) == 1 for t in env.trajectories())

    def test_episodes_end_after_15_actions(self, env):
        env.reset()
        for n in range(15):
            assert not env.done.any()
            obs = env.step([int(np.flatnonzero(o["map"]["ghost"])[0]) for o in env.observe()])
        assert env.done.all() and all(o["step"] == 15 for o in obs)

    def test_step_before_reset_is_refused(self):
        env = cosmo.Env(CONNECTIVITY, R2R_SUBSET)
        with pytest.raises(RuntimeError, match=r"call reset\(\) first"):
            env.step([-1])


class TestBatches:
    def test_reset_walks_the_annotations_in_order_and_starts_over(self):
        ids = instr_ids_of(R2R_SUBSET)
        env = cosmo.Env(CONNECTIVITY, R2R_SUBSET, batch_size=90)
        assert len(env) == len(ids) == 204
        got = []
        for size in (90, 90, 24):
            env.reset()
            assert len(env.instr_ids) == size
            got += env.instr_ids
        assert got == ids
        env.reset(batch_size=3)
        assert env.instr_ids == ids[:3]

    def test_reset_on_one_id_or_index_and_not_with_a_batch_size(self, env):
        ids = instr_ids_of(R2R_SUBSET)
        assert [o["instr_id"] for o in env.reset(ids[4])] == [ids[4]]
        assert [o["instr_id"] for o in env.reset(6)] == [ids[6]]
        with pytest.raises(ValueError, match=re.escape("pass episodes or batch_size, not both")):
            env.reset([ids[0]], batch_size=2)

    def test_task_is_case_insensitive(self):
        assert len(cosmo.Env(CONNECTIVITY, R2R_SUBSET, task="R2R")) == 204

    def test_reset_by_instr_id_and_index(self, env):
        ids = instr_ids_of(R2R_SUBSET)
        obs = env.reset([ids[7], 2, np.int64(5)])
        assert [o["instr_id"] for o in obs] == [ids[7], ids[2], ids[5]]
        with pytest.raises(cosmo.NotFoundError, match="instr_id nope_0"):
            env.reset(["nope_0"])
        with pytest.raises(IndexError, match="episode index 204"):
            env.reset([204])
        with pytest.raises(ValueError, match="at least one"):
            env.reset([])

    def test_predictions_keep_every_batch_and_the_latest_run(self, env):
        ids = instr_ids_of(R2R_SUBSET)
        env.reset([3, 1])
        env.step([-1, -1])
        env.reset([1, 0])
        env.step([int(np.flatnonzero(o["map"]["ghost"])[0]) for o in env.observe()])
        preds = env.predictions()
        assert [p["instr_id"] for p in preds] == [ids[0], ids[1], ids[3]]
        assert [len(p["trajectory"]) for p in preds] == [2, 2, 1]

    def test_write_predictions_refuses_to_overwrite_without_force(self, env, tmp_path):
        env.reset()
        env.step(env.expert_actions())
        out = tmp_path / "p.json"
        env.write_predictions(out)
        with open(out) as f:
            assert json.load(f) == env.predictions()
        out.write_text("keep")
        with pytest.raises(FileExistsError, match="force=True"):
            env.write_predictions(out)
        assert out.read_text() == "keep"
        env.write_predictions(out, force=True)
        with open(out) as f:
            assert json.load(f) == env.predictions()

    def test_reverie_objects_are_written_as_pred_obj_id(self, env):
        env.reset()
        env.set_objects(["7", 12, None, "007"])
        got = [t.get("predObjId") for t in env.trajectories()]
        assert got == [7, 12, None, "007"]  # "007" is no number: kept as text


class TestConstruction:
    def test_from_specs_matches_the_annotation_file(self):
        with open(R2R_SUBSET) as f:
            it = json.load(f)[0]
        spec = {"instr_id": f"{it['path_id']}_0", "scan": it["scan"], "path": it["path"],
                "heading": it["heading"], "goals": it["path"][-1:], "instruction": it["instructions"][0]}
        a = cosmo.Env.from_specs(CONNECTIVITY, [spec]).reset()
        b = cosmo.Env(CONNECTIVITY, R2R_SUBSET).reset([0])
        assert json.dumps(a, default=np.ndarray.tolist) == json.dumps(b, default=np.ndarray.tolist)

    def test_bad_specs_name_the_item_and_the_key(self):
        vp = first_vp("8194nk5LbLH")
        good = {"instr_id": "x", "scan": "8194nk5LbLH", "start": vp, "heading": 0.0}
        for change, key in [({"headng": 1.0}, "specs[1].headng"), ({"heading": "n"}, "specs[1].heading"),
                            ({"instr_id": None}, "specs[1].instr_id"), ({"start": None}, "specs[1].start")]:
            with pytest.raises(cosmo.DataError) as e:
                cosmo.Env.from_specs(CONNECTIVITY, [good, {**good, "instr_id": "y", **change}])
            assert e.value.key == key
        with pytest.raises(cosmo.DataError, match="viewpoint nowhere is not an included viewpoint") as e:
            cosmo.Env.from_specs(CONNECTIVITY, [{**good, "start": "nowhere"}])
        assert e.value.key == "x field start"
        with pytest.raises(cosmo.NotFoundError, match="noscan"):
            cosmo.Env.from_specs(CONNECTIVITY, [{**good, "scan": "noscan"}])
        with pytest.raises(cosmo.DataError, match="duplicate instr_id"):
            cosmo.Env.from_specs(CONNECTIVITY, [good, good])

    def test_bad_arguments(self, tmp_path):
        with pytest.raises(ValueError, match='got "vln"'):
            cosmo.Env(CONNECTIVITY, R2R_SUBSET, task="vln")
        with pytest.raises(ValueError, match="batch_size 0"):
            cosmo.Env(CONNECTIVITY, R2R_SUBSET, batch_size=0)
        with pytest.raises(FileNotFoundError):
            cosmo.Env(CONNECTIVITY, tmp_path / "missing.json")
        with pytest.raises(cosmo.DataError):
            cosmo.Env(tmp_path / "no_dir", R2R_SUBSET)
