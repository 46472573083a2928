"""Helpers of the tests that run ``activetrack`` commands as separate processes."""

from __future__ import annotations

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
