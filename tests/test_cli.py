"""The command line on bad input: one line naming what is wrong, a non-zero exit, no traceback."""

from __future__ import annotations

import subprocess
import sys

import pytest


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "webui.cli", *args], capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("args, says", [
    (("sim", "--scenario", "nowhere"), "nowhere.toml: no such file"),
    (("eval", "--scenarios", "nowhere", "--trials", "1"), "nowhere.toml: no such file"),
])
def test_a_missing_scenario_is_one_line_and_exit_2(args, says, tmp_path):
    r = _run(*args, *(("--out", str(tmp_path / "r")) if args[0] == "eval" else ()))
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and says in r.stderr and "Traceback" not in r.stderr


def test_a_bad_configuration_value_names_its_key(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[planner]\nmethod = "coin-flip"\n')
    r = _run("sim", "--config", str(bad))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "config.planner.method: 'coin-flip' is not a decision method" in r.stderr
