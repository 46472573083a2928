"""Serve a dashboard: open its viser server on a checked address, keep the command alive until Ctrl+C.

Shared by the serving commands (demo, replay, run); the run log's options and its failure callback
are those of the commands that drive a robot (demo, run).
"""

from __future__ import annotations

import argparse
import socket
import threading
import time
from typing import Any

from tracker.types import InvalidInputError

__all__ = ["DEFAULT_PORT", "check_address", "open_server", "serve_until_interrupted", "add_log_options",
           "check_log_options", "on_log_failure"]

DEFAULT_PORT = 8080
"""The dashboard's port when none is asked for; when it is busy, viser takes the next free one."""


def open_server(host: str, port: int | None) -> Any:
    """A ``viser.ViserServer`` listening on ``host:port``, checked first by :func:`check_address`.

    Args:
        host: the bind address (``--host``).
        port: the port asked for (``--port``): it must be free; 0 is any free port; None is
            :data:`DEFAULT_PORT`, or the next free one when that is busy.

    Raises:
        InvalidInputError: see :func:`check_address`.
    """
    import viser

    check_address(host, port)
    return viser.ViserServer(host=host, port=DEFAULT_PORT if port is None else port, verbose=False)


def check_address(host: str, port: int | None) -> None:
    """Refuse an address viser would not report: it takes the next port when the one asked for is
    busy, and hangs (its server thread dies; Ctrl+C does not help) on a port out of range or an
    address it cannot bind.

    Args:
        host: the bind address (``--host``).
        port: as for :func:`open_server`.

    Raises:
        InvalidInputError: ``port`` is out of range or cannot be listened on (in use), or ``host``
            does not resolve to an address of this machine.
    """
    if port is not None and not 0 <= port <= 65535:
        raise InvalidInputError(f"port {port}: must be between 0 and 65535 (0: any free port)")
    try:
        _try_bind(host, 0)
    except OSError as err:
        raise InvalidInputError(f"host {host}: cannot listen there ({err.strerror or err}); choose another --host") from None
    if port:
        try:
            _try_bind(host, port)
        except OSError as err:
            raise InvalidInputError(f"port {port} on {host}: cannot listen there ({err.strerror or err}); "
                                    "choose another --port, or leave it out for the first free one") from None


def _try_bind(host: str, port: int) -> None:
    """Bind (and release) every address ``host`` resolves to, as viser's server will.

    Raises:
        OSError: the host does not resolve, or an address is in use or not on this machine.
    """
    for family, kind, proto, _, address in socket.getaddrinfo(host, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE):
        with socket.socket(family, kind, proto) as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as asyncio's server does
            s.bind(address)


def serve_until_interrupted(exit_after: float | None) -> None:
    """Block until Ctrl+C, or for ``exit_after`` seconds when given (smoke tests)."""
    t0 = time.monotonic()
    try:
        while exit_after is None or time.monotonic() - t0 < exit_after:
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass


def add_log_options(parser: argparse.ArgumentParser, *, log_help: str) -> None:
    """``--log RUN.mcap``, ``--no-camera-preview`` and ``--stop-on-log-failure`` (``log_help``: what ``--log`` does)."""
    parser.add_argument("--log", default=None, metavar="RUN.mcap", help=log_help)
    parser.add_argument("--no-camera-preview", action="store_true",
                        help="with --log, keep no camera preview in the log (by default a few small JPEG frames a second, "
                             "which may show people)")
    parser.add_argument("--stop-on-log-failure", action="store_true",
                        help="with --log, stop the robot and exit (status 1) when the run log cannot be written "
                             "(by default the run goes on unlogged, with an error line and a dashboard notice)")


def check_log_options(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """Refuse ``--stop-on-log-failure`` without ``--log`` (the parser's one-line error, exit 2)."""
    if args.stop_on_log_failure and not args.log:
        parser.error("--stop-on-log-failure needs --log")


def on_log_failure(line: str, *, agent: Any, dashboard: Any, stop: bool, stopped: threading.Event) -> None:
    """The run log's failure callback of a command that drives a robot (the error line is already in the
    terminal): with ``stop``, the agent's latched stop (a zero command at once) and ``stopped`` set, which
    ends the command; a notice on the dashboard (when there is one) either way."""
    if stop:
        agent.request_stop("the run log cannot be written")
        stopped.set()
    if dashboard is not None:
        what = "the robot was stopped" if stop else "the run goes on without a log"
        dashboard.notify(f"Run log failed: {what}", line)
