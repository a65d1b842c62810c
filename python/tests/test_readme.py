"""The README's "From Python" examples run as written (on the real data)."""

import re
import warnings
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[2] / "README.md"


def python_blocks():
    text = README.read_text()
    section = text.split("## From Python", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```python\n(.*?)```", section, flags=re.S)


def test_the_section_has_an_example_for_each_part():
    code = "\n".join(python_blocks())
    for name in ["MatterSim.Simulator", "cosmo.score", "cosmo.Env", "cosmo.Tokenizer",
                 "cosmo.synth", "cosmo.Agent.load"]:
        assert name in code, name


def test_examples_run(data, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    ns = {}
    ran = 0
    for block in python_blocks():
        if "Agent.load" in block:
            continue  # needs a trained demo run; tests/test_agent.py covers Agent
        block = block.replace("../shared/data", str(data))
        with warnings.catch_warnings():
            # Scoring a subset warns about the unpredicted items, as it should.
            warnings.simplefilter("ignore", UserWarning)
            exec(compile(block, str(README), "exec"), ns)
        ran += 1
    assert ran >= 5
    out = capsys.readouterr().out
    assert "100.0 100.0" in out
    assert "[101, 3328, 2627, 1996, 2795, 102]" in out
    assert "(2, 6) int64 [4 6]" in out
    assert (tmp_path / "expert_preds.json").is_file()
