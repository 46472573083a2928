"""Run log write failures (disk full, file removed, permission lost on a new part), injected: the agent keeps cycling,
the failure is reported once (terminal and dashboard), what was written before reads back, and with
``stop_on_failure`` the run stops with the robot stopped."""

from __future__ import annotations

import errno
import logging
import os
from pathlib import Path

import numpy as np
import pytest

from hsr_bridge.runlog import RunLogError, RunLogOptions, RunLogWriter, read_run, records_for_metrics
from hsr_bridge.runlog import _writer
from tests.test_runlog import make_frame, make_snapshot
from tracker.config import TrackerConfig
from tracker.types import Command

FAST = dict(particles__num_particles=400, particles__ess_threshold=200.0, planner__time_budget_s=0.02,
            view_selection__num_candidates=64)


def _disk_full(*_args, **_kwargs):
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def _half_then_full(part_file):
    """A write that gets half of its bytes onto the disk, then fails: a torn chunk."""
    real = part_file.write

    def write(data):
        real(bytes(data[: len(data) // 2]))
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    return write


def _errors(caplog) -> list[logging.LogRecord]:
    return [r for r in caplog.records if r.levelno >= logging.ERROR and r.name.startswith("hsr_bridge.runlog")]


@pytest.mark.parametrize("torn", [False, True], ids=["write-refused", "torn-chunk"])
def test_a_full_disk_is_reported_once_and_what_was_written_before_reads_back(tmp_path, monkeypatch, caplog, torn):
    rng = np.random.default_rng(1)
    path = tmp_path / "run.mcap"
    seen: list[str] = []
    w = RunLogWriter(path, on_failure=seen.append)
    snaps = [make_snapshot(k, rng) for k in range(50)]
    for s in snaps[:20]:
        w.write_cycle(s, make_frame(s))
    w.flush()   # 20 cycles on disk
    size = path.stat().st_size
    monkeypatch.setattr(w._file, "write", _half_then_full(w._file) if torn else _disk_full)
    for s in snaps[20:30]:
        w.write_cycle(s, make_frame(s))   # into the in-memory chunk
    w.flush()   # the background thread's flush: fails
    for s in snaps[30:]:
        w.write_cycle(s, make_frame(s))   # never raises
    w.write_operator_event(3.0, "stop", "after the failure")
    w.flush()
    w.close()
    w.close()
    assert w.failed is not None and seen == [w.failed]   # the callback once
    assert str(path) in w.failed and "No space left on device (ENOSPC)" in w.failed and "goes on without a log" in w.failed
    errors = _errors(caplog)
    assert len(errors) == 1 and errors[0].getMessage() == w.failed
    assert w.dropped_cycles == 20 and w.cycles == 30
    run = read_run(path)
    assert run.truncated and [s.cycle for s in run.snapshots] == list(range(20))
    assert all(np.array_equal(r.estimate, s.estimate) for r, s in zip(run.snapshots, snaps))
    assert path.stat().st_size == size   # a torn chunk is cut off


def test_a_removed_file_and_a_part_that_cannot_be_created_are_failures_too(tmp_path, monkeypatch, caplog):
    rng = np.random.default_rng(2)
    gone = tmp_path / "gone.mcap"
    w = RunLogWriter(gone)
    w.write_cycle(make_snapshot(0, rng), None)
    w.flush()
    gone.unlink()
    w.write_cycle(make_snapshot(1, rng), None)
    w.flush()
    assert w.failed is not None and "removed" in w.failed and "(ENOENT)" in w.failed
    w.close()

    real_open = os.open

    def refuse_new_parts(p, *args, **kwargs):
        if str(p).endswith(".001.mcap"):
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(p))
        return real_open(p, *args, **kwargs)

    monkeypatch.setattr(_writer.os, "open", refuse_new_parts)
    path = tmp_path / "run.mcap"
    w = RunLogWriter(path, options=RunLogOptions(part_max_s=1.0))
    for k in range(25):
        w.write_cycle(make_snapshot(k, rng), None)   # the part ends after 1 s: the next cannot be created
    w.close()
    assert w.failed is not None and "run.001.mcap" in w.failed and "Permission denied (EACCES)" in w.failed
    assert len(_errors(caplog)) == 2
    run = read_run(path)
    assert not run.truncated and [s.cycle for s in run.snapshots] == list(range(10))   # the first part is complete


def test_a_log_that_cannot_be_created_is_refused_at_start_in_one_line(tmp_path, capsys):
    from webui import cli

    with pytest.raises(RunLogError) as err:
        RunLogWriter(tmp_path / "no" / "such" / "folder" / "run.mcap")
    assert str(err.value).startswith(f"run log {tmp_path}/no/such/folder/run.mcap: cannot create it: ")
    assert "(ENOENT)" in str(err.value) and "\n" not in str(err.value)
    assert cli.main(["demo", "--log", str(tmp_path / "no" / "run.mcap"), "--port", "0", "--exit-after", "0"]) == 2
    out, err_text = capsys.readouterr()
    assert err_text.count("\n") == 1 and err_text.startswith("activetrack demo: run log ") and "cannot create it" in err_text
    with pytest.raises(SystemExit) as ex:
        cli.main(["demo", "--stop-on-log-failure"])
    assert ex.value.code == 2 and "--stop-on-log-failure needs --log" in capsys.readouterr().err
    with pytest.raises(SystemExit) as ex:
        cli.main(["run", "--ros", "--stop-on-log-failure"])
    assert ex.value.code == 2 and "--stop-on-log-failure needs --log" in capsys.readouterr().err


def test_the_agent_keeps_cycling_when_the_log_fails_mid_run(tmp_path, monkeypatch, caplog):
    """A simulated run logged through the runner listener; the disk fills at 4 s: every cycle still runs and commands
    the robot, the listener stays, the log keeps the cycles before the failure."""
    from hsr_bridge.runlog import make_listener
    from hsr_bridge.sim import SimulatedHSR
    from tracker.agent import TrackerAgent
    from tracker.runner import AgentRunner

    cfg = TrackerConfig().replace(**FAST)
    sim = SimulatedHSR(None, "occlusion", cfg, seed=7)
    agent = TrackerAgent(cfg, world=sim.world.world_map(), seed=7)
    runner = AgentRunner(sim, agent)
    commands: list[Command] = []
    real_command = sim.command
    monkeypatch.setattr(sim, "command", lambda c: (commands.append(c), real_command(c))[1])
    path = tmp_path / "sim.mcap"
    w = RunLogWriter(path, config=cfg)
    listener = make_listener(w, agent=agent, ground_truth=sim.ground_truth)
    runner.add_listener(listener)
    runner.run(until_t=4.0)
    w.flush()
    before = w.cycles
    monkeypatch.setattr(w._file, "write", _disk_full)
    runner.run(until_t=8.0)
    w.flush()
    after = runner.cycles
    w.close()
    assert w.failed is not None and len(_errors(caplog)) == 1
    assert listener in runner._listeners and after > before + 30 and len(commands) == after
    assert w.dropped_cycles == after - w.cycles and w.cycles >= before
    run = read_run(path)
    assert run.truncated and [s.cycle for s in run.snapshots] == list(range(before))
    assert len(records_for_metrics(run)) == before


def _demo(tmp_path: Path, *, stop: bool):
    from webui.demo import build_demo

    app = build_demo(port=0, start=False, realtime=False, method="greedy", slot_s=0.0, log_path=str(tmp_path / "demo.mcap"),
                     config=TrackerConfig().replace(**FAST), log_options=RunLogOptions(stop_on_failure=stop))
    app.dashboard.attach()
    return app


@pytest.mark.parametrize("stop", [False, True], ids=["goes-on", "stop-on-log-failure"])
def test_the_demo_tells_the_operator_and_with_the_option_stops_the_robot(tmp_path, monkeypatch, caplog, stop):
    app = _demo(tmp_path, stop=stop)
    try:
        sent: list[Command] = []
        real_command = app.sim.command
        monkeypatch.setattr(app.sim, "command", lambda c: (sent.append(c), real_command(c))[1])
        for _ in range(20):
            app.runner.cycle()
        app.log.flush()
        assert app.dashboard.notice is None
        monkeypatch.setattr(app.log._file, "write", _disk_full)
        for _ in range(5):
            app.runner.cycle()
        n_sent = len(sent)
        app.log.flush()   # fails: the callback runs here
        assert app.log.failed is not None and len(_errors(caplog)) == 1
        assert "Run log failed" in app.dashboard.notice.content and "ENOSPC" in app.dashboard.notice.content
        for _ in range(5):
            assert app.runner.cycle() is not None   # the agent loop goes on in both cases
        if stop:
            assert app.log_stopped.is_set() and app.agent.safety.stop_reason == "the run log cannot be written"
            assert sent[n_sent] == Command.stop()   # a zero command at once, from the failure itself
            assert all(c.vx == 0 and c.vy == 0 and c.wz == 0 for c in sent[n_sent:])
            assert "the robot was stopped" in app.dashboard.notice.content
            app.serve(exit_after=30.0)   # returns at once
        else:
            assert not app.log_stopped.is_set() and app.agent.safety.stop_reason is None
            assert "goes on without a log" in app.dashboard.notice.content
    finally:
        app.close()
    run = read_run(tmp_path / "demo.mcap")
    assert run.truncated and len(run.snapshots) == 20


def test_demo_with_stop_on_log_failure_exits_1_with_one_line(tmp_path, monkeypatch, capsys):
    """The command itself: the disk fills at the first flush after the header; the demo stops and exits 1."""
    from webui import cli

    real_write = _writer._PartFile.write

    def fill_up(self, data):
        if getattr(self, "_header_done", False):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real_write(self, data)

    real_flush = _writer._PartFile.flush

    def flush(self):
        real_flush(self)
        self._header_done = True   # the header, channels and metadata are written; the next write fails

    monkeypatch.setattr(_writer._PartFile, "write", fill_up)
    monkeypatch.setattr(_writer._PartFile, "flush", flush)
    path = tmp_path / "cli.mcap"
    rc = cli.main(["demo", "--log", str(path), "--stop-on-log-failure", "--port", "0", "--slot", "0", "--method", "greedy",
                   "--exit-after", "60"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 1 and err[-1].startswith("activetrack demo: robot stopped, demo ended (--stop-on-log-failure): run log ")
    assert "No space left on device (ENOSPC)" in err[-1] and "the run stops (stop_on_failure)" in err[-1]
    assert read_run(path).truncated


def test_the_ros_session_stops_the_robot_on_a_log_failure(tmp_path):
    """``activetrack run``'s failure callback, with stand-ins for the robot side (the ROS wiring is tested elsewhere)."""
    from types import SimpleNamespace

    from webui.run_ros import RosSession

    stops: list[str] = []
    agent = SimpleNamespace(request_stop=stops.append)
    runner = SimpleNamespace(agent=agent)
    notices: list[tuple[str, str]] = []
    dashboard = SimpleNamespace(notify=lambda title, body: notices.append((title, body)))
    for stop in (False, True):
        writer = SimpleNamespace(options=RunLogOptions(stop_on_failure=stop))
        session = RosSession(None, agent, runner, writer, dashboard)
        session.on_log_failure("run log x: write failed: No space left on device (ENOSPC)")
        assert session.log_stopped.is_set() == stop
    assert stops == ["the run log cannot be written"]
    assert [t for t, _ in notices] == ["Run log failed: the run goes on without a log", "Run log failed: the robot was stopped"]


def test_a_stuck_disk_does_not_hold_up_write_cycle(tmp_path, monkeypatch):
    """Only the flush thread touches the disk: while a flush hangs inside a write, cycles still go into memory at
    once; when the disk comes back, all of them reach the file."""
    import threading
    import time

    rng = np.random.default_rng(5)
    path = tmp_path / "stuck.mcap"
    w = RunLogWriter(path)
    real = w._file.write
    entered, release = threading.Event(), threading.Event()

    def stuck(data):
        entered.set()
        release.wait(30.0)
        return real(data)

    monkeypatch.setattr(w._file, "write", stuck)
    w.write_cycle(make_snapshot(0, rng), None)
    hung = threading.Thread(target=w.flush)
    hung.start()
    assert entered.wait(10.0)
    t0 = time.monotonic()
    for k in range(1, 21):
        w.write_cycle(make_snapshot(k, rng), None)
    elapsed = time.monotonic() - t0
    release.set()
    hung.join(10.0)
    w.close()
    assert elapsed < 2.0 and w.failed is None
    run = read_run(path)
    assert not run.truncated and [s.cycle for s in run.snapshots] == list(range(21))
