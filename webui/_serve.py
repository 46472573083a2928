"""Keep a serving command (demo, replay) alive until Ctrl+C or an optional time limit."""

from __future__ import annotations

import time


def serve_until_interrupted(exit_after: float | None) -> None:
    """Block until Ctrl+C, or for ``exit_after`` seconds when given (smoke tests)."""
    t0 = time.monotonic()
    try:
        while exit_after is None or time.monotonic() - t0 < exit_after:
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass
