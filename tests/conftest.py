"""Settings shared by the whole suite: hypothesis profiles.

``ci`` (loaded when the environment has ``CI=true``, as CI runs) derandomizes hypothesis: every
property test draws the same examples in every run, so a CI result does not depend on the luck of
the draw, and no example database is read or written. A failure found locally (where the draws
stay random) is kept as an explicit ``@example`` on its test, so CI checks it in every run too.
"""

from __future__ import annotations

import os

from hypothesis import settings

settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI") == "true":
    settings.load_profile("ci")
