"""``python -m hsr_bridge.runlog RUN.mcap``: the same as ``activetrack metrics RUN.mcap``."""

import sys

from ._command import main

sys.exit(main())
