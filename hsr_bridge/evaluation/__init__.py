"""``activetrack eval``: seeded trials of scenarios x methods in the simulator, and their report.

Each trial runs one scenario with one decision method and one seed, headless and as fast as the
CPU allows, and is scored by :mod:`tracker.metrics` from the agent's cycles and the simulator's
ground truth (:mod:`._trial`). Trials are grouped into shards written to disk as they finish, run
in a process pool or on Ray, and resumed after an interruption (:mod:`._sweep`). The report gives
every criterion with its interval and the pre-registered paired comparisons (:mod:`._report`,
:mod:`._stats`). The rule from the simulator's ground truth to the four contexts is
:func:`true_context` (:mod:`._truth`).
"""

from ._command import main as main
from ._report import PAPER as PAPER
from ._report import PRIMARY_COMPARISONS as PRIMARY_COMPARISONS
from ._report import compare_reports as compare_reports
from ._report import write_report as write_report
from ._stats import Interval as Interval
from ._stats import bootstrap_interval as bootstrap_interval
from ._stats import holm as holm
from ._stats import km_median as km_median
from ._stats import minimum_detectable_difference as minimum_detectable_difference
from ._stats import paired_difference as paired_difference
from ._stats import restricted_mean as restricted_mean
from ._sweep import PRESETS as PRESETS
from ._sweep import SCENARIOS as SCENARIOS
from ._sweep import Preset as Preset
from ._sweep import Shard as Shard
from ._sweep import SweepHeader as SweepHeader
from ._sweep import load_shards as load_shards
from ._sweep import plan_shards as plan_shards
from ._sweep import run_sweep as run_sweep
from ._trial import TIMING_COLUMNS as TIMING_COLUMNS
from ._trial import Budget as Budget
from ._trial import Sensing as Sensing
from ._trial import TrialResult as TrialResult
from ._trial import run_trial as run_trial
from ._trial import with_budget as with_budget
from ._truth import TRUE_CONTEXT as TRUE_CONTEXT
from ._truth import true_context as true_context
