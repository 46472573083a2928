"""The command line on bad input: one line naming what is wrong, a non-zero exit, no traceback, no hang.

Each case runs the real command in a subprocess with a timeout, so a command that hangs fails.
"""

from __future__ import annotations

import socket
import subprocess
import sys

import pytest

TIMEOUT_S = 60
"""Every case exits within a second or two; a hang (viser on a bad port, a NaN duration) fails here."""


def _run(*args: str, python: str = "") -> subprocess.CompletedProcess:
    """``activetrack ARGS`` in a fresh interpreter; ``python`` runs first (to hide a module)."""
    code = f"import sys\n{python}\nfrom webui.cli import main\nsys.exit(main(sys.argv[1:]))"
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=TIMEOUT_S)


def _assert_refused(r: subprocess.CompletedProcess, says: str, code: int = 2) -> None:
    assert "Traceback" not in r.stderr, r.stderr
    assert r.returncode == code, r.stderr
    assert r.stderr.strip().count("\n") == 0, r.stderr
    assert says in r.stderr, r.stderr


@pytest.fixture
def busy_port():
    """A port something listens on (for as long as the test runs)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        yield s.getsockname()[1]


@pytest.mark.parametrize("args, says", [
    (("sim", "--scenario", "nowhere"), "nowhere.toml: no such file"),
    (("eval", "--scenarios", "nowhere", "--trials", "1"), "nowhere.toml: no such file"),
    (("sim", "--duration", "nan"), "activetrack sim: argument --duration: must be a finite number of seconds > 0, got 'nan'"),
    (("sim", "--duration", "-5"), "argument --duration: must be a finite number of seconds > 0, got '-5'"),
    (("sim", "--duration", "0"), "argument --duration: must be a finite number of seconds > 0, got '0'"),
    (("sim", "--seed", "-1"), "activetrack sim: argument --seed: must be an integer >= 0, got '-1'"),
    (("eval", "--seed", "-1"), "activetrack eval: argument --seed: must be an integer >= 0, got '-1'"),
    (("eval", "--trials", "0"), "activetrack eval: argument --trials: must be an integer >= 1, got '0'"),
    (("eval", "--workers", "0"), "activetrack eval: argument --workers: must be an integer >= 1, got '0'"),
    (("demo", "--seed", "-5"), "activetrack demo: argument --seed: must be an integer >= 0, got '-5'"),
    (("demo", "--exit-after", "inf"), "argument --exit-after: must be a finite number of seconds >= 0, got 'inf'"),
    (("demo", "--port", "99999"), "activetrack demo: port 99999: must be between 0 and 65535"),
    (("demo", "--port", "-1"), "activetrack demo: port -1: must be between 0 and 65535"),
    (("demo", "--host", "nosuch.invalid", "--insecure"), "activetrack demo: host nosuch.invalid: cannot listen there"),
    (("run", "--ros", "--port", "99999"), "activetrack run: port 99999: must be between 0 and 65535"),
    (("run", "--ros", "--duration", "nan"), "activetrack run: argument --duration: must be a finite number of seconds >= 0"),
    (("run", "--ros", "--seed", "-1"), "activetrack run: argument --seed: must be an integer >= 0"),
    (("fake-hsr", "--seed", "-1"), "activetrack fake-hsr: argument --seed: must be an integer >= 0"),
    (("fake-hsr", "--duration", "-1"), "activetrack fake-hsr: argument --duration: must be a finite number of seconds >= 0"),
    (("sim", "--method", "coin-flip"), "activetrack sim: argument --method: invalid choice: 'coin-flip'"),
    (("config", "--bogus"), "activetrack config: unrecognized arguments: --bogus"),
    (("no-such-command",), "activetrack: unknown command 'no-such-command'"),
])
def test_bad_input_is_one_line_and_exit_2(args, says, tmp_path):
    _assert_refused(_run(*args, *(("--out", str(tmp_path / "r")) if args[0] == "eval" else ())), says)


def test_eval_checks_every_scenario_before_the_first_trial(tmp_path):
    out = tmp_path / "r"
    r = _run("eval", "--scenarios", "occlusion", "occlusoin", "--trials", "1", "--methods", "passive", "--out", str(out))
    _assert_refused(r, "activetrack eval: occlusoin.toml: no such file")
    assert not list(out.glob("shards/*.json"))  # the valid scenario's trial did not run either


def test_an_explicit_busy_port_is_refused_not_moved(busy_port):
    r = _run("demo", "--port", str(busy_port), "--exit-after", "0")
    _assert_refused(r, f"activetrack demo: port {busy_port} on 127.0.0.1: cannot listen there")
    assert "dashboard at" not in r.stdout


def test_the_default_port_moves_on_when_busy(busy_port, monkeypatch):
    """Without --port the dashboard takes the first free port from 8080 (here: from a busy one)."""
    import webui._serve as serve

    monkeypatch.setattr(serve, "DEFAULT_PORT", busy_port)
    server = serve.open_server("127.0.0.1", None)
    try:
        assert server.get_port() not in (busy_port, 0)
    finally:
        server.stop()


@pytest.mark.parametrize("args", [("fake-hsr", "--duration", "0"), ("run", "--ros", "--duration", "0")])
def test_ros_commands_without_rclpy_say_to_install_the_ros_extra(args):
    r = _run(*args, python="sys.modules['rclpy'] = None  # as if rclpy were not installed")
    _assert_refused(r, f"activetrack {args[0]}: needs ROS 2")
    assert "pip install -e '.[ros]'" in r.stderr and "rclpy" in r.stderr


def test_a_bad_configuration_value_names_its_key(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[planner]\nmethod = "coin-flip"\n')
    _assert_refused(_run("sim", "--config", str(bad)), "config.planner.method: 'coin-flip' is not a decision method")


def test_a_configuration_that_breaks_a_rule_across_keys_is_refused_by_every_command(tmp_path):
    bad = tmp_path / "blind.toml"
    bad.write_text("[sensor]\nd_min = 11.0\n")  # beyond d_max = 10: the camera would see nothing
    says = "config.sensor.d_min: 11.0 must be below d_max (10.0)"
    r = _run("config", str(bad))
    assert r.returncode == 1 and says in r.stdout and "Traceback" not in r.stderr
    for command in ("sim", "demo"):
        _assert_refused(_run(command, "--config", str(bad)), f"activetrack {command}: {bad}: {says}")


@pytest.mark.parametrize("module, shows", [
    ("webui.demo", ["--seed SEED random seed (reproduces the run) (default: 0)", "(default: occlusion)",
                    "(default: 8080, or the next free one)", "(default: realistic)"]),
    ("hsr_bridge.headless", ["(default: despot)", "(default: 0)", "(default: the scenario's)"]),
    ("hsr_bridge.evaluation._command", ["(default: reports/eval)", "(default: 10)", "(default: trials)"]),
    ("webui.run_ros", ["(default: 127.0.0.1)", "(default: 8080, or the next free one)", "(default: 0)"]),
    ("hsr_bridge.ros.fake_hsr", ["(default: 16UC1)", "(default: 0)"]),
])
def test_help_shows_the_defaults_but_not_the_token(module, shows, capsys, monkeypatch):
    import importlib

    monkeypatch.setenv("ACTIVETRACK_TOKEN", "s3cret-token")
    monkeypatch.setenv("COLUMNS", "100")
    with pytest.raises(SystemExit) as exit_:
        importlib.import_module(module).main(["--help"])
    assert exit_.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    for wanted in shows:
        assert wanted in text
    assert "s3cret-token" not in text and "(default: None)" not in text and "(default: False)" not in text
