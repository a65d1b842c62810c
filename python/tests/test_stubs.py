"""The hand-written type stubs (py_src/cosmo/_native.pyi, py_src/MatterSim/
__init__.pyi) match the built module, as mypy's stubtest sees them.

`cosmo` is checked with its submodules, so `cosmo._native` is among the
three modules; naming it as well makes mypy see the stub twice ("Duplicate
module named 'cosmo._native'"). An allowlist, python/stubtest-allowlist.txt,
is passed when it exists (none is needed at present).
"""

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

ALLOWLIST = Path(__file__).resolve().parents[1] / "stubtest-allowlist.txt"


@pytest.mark.skipif(
    importlib.util.find_spec("mypy") is None, reason="needs mypy (pip install mypy)"
)
def test_stubtest(tmp_path):
    cmd = [sys.executable, "-m", "mypy.stubtest", "cosmo", "MatterSim"]
    if ALLOWLIST.is_file():
        cmd += ["--allowlist", str(ALLOWLIST)]
    # From an empty folder: the installed package is checked, and no mypy
    # configuration or source folder of the working directory interferes.
    run = subprocess.run(
        cmd, cwd=tmp_path, capture_output=True, text=True, timeout=600
    )
    assert run.returncode == 0, (
        f"{' '.join(cmd)} exited {run.returncode}:\n{run.stdout}{run.stderr}"
    )
