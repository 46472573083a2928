"""Helpers of the tests that run ``activetrack`` commands as separate processes."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time


def activetrack(*args: str) -> list[str]:
    """The command line of ``activetrack ARGS`` with this interpreter."""
    return [sys.executable, "-m", "webui.cli", *args]


def stop(proc: subprocess.Popen, sig: int = signal.SIGINT, timeout: float = 15.0) -> str:
    """Send ``sig`` (if still running), wait up to ``timeout`` s (then kill); returns its output."""
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
    return out or ""


def wait_for(cond, timeout_s: float, *procs: subprocess.Popen, poll_s: float = 0.05) -> bool:
    """Poll ``cond()`` until it holds (True), ``timeout_s`` passes or one of ``procs`` exits (False)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if any(p.poll() is not None for p in procs):
            return False
        if cond():
            return True
        time.sleep(poll_s)
    return False


def ros_child_env(ros_env: dict[str, str]) -> dict[str, str]:
    """The environment of a child process on a test's ROS domain: this one's, with ``ros_env`` (the
    domain id and localhost discovery) instead of the deprecated ROS_LOCALHOST_ONLY, unbuffered output."""
    env = dict(os.environ)
    env.pop("ROS_LOCALHOST_ONLY", None)
    env.update(ros_env)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def join_ros_domain(monkeypatch, ros_env: dict[str, str]) -> None:
    """Put this process on the test's ROS domain too (for in-process nodes), on this machine only."""
    for k, v in ros_env.items():
        monkeypatch.setenv(k, v)
    monkeypatch.delenv("ROS_LOCALHOST_ONLY", raising=False)
