"""cosmo.Agent: a checkpoint trained by the cosmo CLI on a small synthetic
world, run by a Python loop over cosmo.Env, must write bit for bit the
trajectories (and REVERIE objects) that `cosmo eval` writes for it."""

import json
import os
import subprocess

import numpy as np
import pytest

import cosmo

CLI_REASON = "needs COSMO_CLI (the cosmo binary, target/release/cosmo)"

# A tiny model on 6 houses, trained for 4 steps: the oracle is equality
# with `cosmo eval`, not quality. 2 unseen houses x 10 paths x 2
# instructions = 40 val_unseen episodes, two batches of `cosmo eval`'s 32.
CONFIG = """
[run]
name = "agent_oracle"
out_dir = "{out}"
seed = 3
task = "{task}"
[data]
max_instr_len = 40
[data.synth]
seed = 5
houses = 6
feature_dim = 16
logit_dim = 0
train_paths = 4
val_seen_paths = 1
unseen_paths = 10
instructions_per_path = 2
unseen_fraction = 0.34
[model]
preset = "tiny"
feat_dim = 16
max_positions = 48
max_steps = 20
og_head = {og_head}
[finetune]
steps = 4
batch = 2
log_every = 1
max_actions = {max_actions}
eval_splits = ["val_unseen"]
optim = {{ lr = 1e-2, warmup = 1, weight_decay = 0.01, grad_clip = 1.0 }}
"""


def cli():
    path = os.environ.get("COSMO_CLI")
    if not path:
        pytest.skip(CLI_REASON)
    return path


def run_cli(*args):
    return subprocess.run([cli(), *args], check=True, capture_output=True, text=True).stdout


def train(tmp, task="r2r", max_actions=15):
    """Trains a tiny run; returns its folder (checkpoints, config.toml, world/)."""
    out = tmp / f"run_{task}_{max_actions}"
    cfg = tmp / f"{task}_{max_actions}.toml"
    cfg.write_text(CONFIG.format(out=out, task=task, max_actions=max_actions,
                                 og_head="true" if task == "reverie" else "false"))
    run_cli("train", "--config", str(cfg), "--quiet")
    return out


def cosmo_eval(run, split="val_unseen"):
    out = run / f"eval_{split}.json"
    run_cli("eval", "--config", str(run / "config.toml"), "--checkpoint", str(run / "best"),
            "--split", split, "--out", str(out))
    with open(out) as f:
        return json.load(f)


def env_of(run, task="r2r", split="val_unseen", **kw):
    world = run / "world"
    if task == "reverie":
        return cosmo.Env(world / "connectivity", world / "REVERIE" / f"REVERIE_{split}.json",
                         task="reverie", bboxes=world / "REVERIE" / "BBoxes.json", **kw)
    return cosmo.Env(world / "connectivity", world / "R2R" / f"R2R_{split}.json", **kw)


def python_eval(agent, env):
    """The evaluation loop a user writes."""
    for _ in range(0, len(env), env.batch_size):
        env.reset()
        while not env.done.all():
            actions = agent.act(env)
            assert actions.dtype == np.int64 and actions.shape == env.done.shape
            env.step(actions)
        agent.finish(env)
    return env.predictions()


@pytest.fixture(scope="module")
def r2r_run(tmp_path_factory):
    return train(tmp_path_factory.mktemp("agent"))


class TestAgentMatchesCosmoEval:
    @pytest.mark.parametrize("task,max_actions", [("r2r", 15), ("r2r", 3), ("reverie", 5)])
    def test_python_loop_writes_the_trajectories_of_cosmo_eval(self, tmp_path, task, max_actions):
        run = train(tmp_path, task, max_actions)
        oracle = cosmo_eval(run)
        agent = cosmo.Agent.load(run / "best")
        assert agent.max_actions == max_actions
        got = python_eval(agent, env_of(run, task))
        assert got == oracle
        # Not a trivial agent: it moves, and (when the budget allows) walks
        # back to where it would best have stopped.
        assert max(len(p["trajectory"]) for p in got) > max_actions
        if task == "reverie":
            assert any("predObjId" in p for p in got)

    def test_val_seen_and_the_manifest_path_work_too(self, r2r_run):
        oracle = cosmo_eval(r2r_run, "val_seen")
        agent = cosmo.Agent.load(str(r2r_run / "best.json"), config=r2r_run / "config.toml")
        assert python_eval(agent, env_of(r2r_run, split="val_seen")) == oracle


class TestAgentState:
    def test_text_state_follows_the_env_batch(self, r2r_run):
        """Interleaving two Envs, or re-running a batch, changes nothing."""
        oracle = {p["instr_id"]: p for p in cosmo_eval(r2r_run)}
        agent = cosmo.Agent.load(r2r_run / "best")
        a, b = env_of(r2r_run), env_of(r2r_run)
        a.reset(range(32))
        b.reset(range(32))
        while not (a.done.all() and b.done.all()):
            for env in (a, b):
                if not env.done.all():
                    env.step(agent.act(env))
        for env in (a, b):
            agent.finish(env)
            assert env.trajectories() == [oracle[i] for i in env.instr_ids]

    def test_misuse_is_refused_with_what_to_do(self, r2r_run):
        agent = cosmo.Agent.load(r2r_run / "best")
        env = env_of(r2r_run)
        with pytest.raises(RuntimeError, match=r"call reset\(\) first"):
            agent.act(env)
        env.reset()
        with pytest.raises(RuntimeError, match=r"call act\(env\) first"):
            agent.finish(env)
        agent.act(env)
        with pytest.raises(RuntimeError, match=r"acted 1 time\(s\) .* stepped 0 time\(s\)"):
            agent.act(env)
        env.step([-1] * len(env.instr_ids))
        agent.finish(env)
        with pytest.raises(RuntimeError, match="already ended"):
            agent.finish(env)
        with pytest.raises(RuntimeError, match=r"call env.reset\(\)"):
            agent.act(env)

    def test_episodes_outside_the_run_are_refused(self, r2r_run):
        agent = cosmo.Agent.load(r2r_run / "best")
        world = r2r_run / "world"
        with open(world / "R2R" / "R2R_val_unseen.json") as f:
            it = json.load(f)[0]
        spec = {"instr_id": "elsewhere_0", "scan": it["scan"], "path": it["path"], "heading": 0.0}
        env = cosmo.Env.from_specs(world / "connectivity", [spec])
        env.reset()
        with pytest.raises(cosmo.NotFoundError, match="not an episode of the agent's data"):
            agent.act(env)

    def test_a_missing_checkpoint_names_the_file(self, tmp_path, r2r_run):
        with pytest.raises(cosmo.DataError) as e:
            cosmo.Agent.load(tmp_path / "nothing", config=r2r_run / "config.toml")
        assert e.value.path.endswith("nothing.json")
        with pytest.raises(cosmo.DataError) as e:
            cosmo.Agent.load(tmp_path / "nothing")
        assert e.value.path.endswith("config.toml")
