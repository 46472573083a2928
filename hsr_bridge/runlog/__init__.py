"""The run log: every cycle's inputs and outputs in an MCAP file, and ``activetrack metrics RUN.mcap``.

Three parts: the writer (:class:`RunLogWriter`, :func:`make_listener`), the reader (:func:`read_run`
and its records, :func:`metrics_of_run`) and the command (:func:`main`); the format they share is in
``_format``.

Channels (all ``message_encoding="json"`` with JSON-schema schemas, which Foxglove opens; the
``mcap-ros2-support`` package that would write ROS 2 CDR is not installed, so schema names follow
the ROS 2 or Foxglove type whose fields the JSON mirrors):

==============================  ===========================  ==========================================
topic                           schema                       one message per
==============================  ===========================  ==========================================
``/activetrack/snapshot``       ``activetrack.Snapshot``     cycle: belief, estimate, action, command...
``/activetrack/frame``          ``activetrack.Frame``        cycle: the frame's t, q, intrinsics,
                                                             detections, laser scan (no images)
``/activetrack/command``        ``geometry_msgs/msg/Twist``  cycle: base twist sent (after safety)
``/activetrack/particles``      ``foxglove.PointCloud``      cycle (optionally decimated): particles
                                                             x, y, z, weight as float32, frame ``map``
``/activetrack/operator``       ``activetrack.OperatorEvent`` operator input
``/activetrack/ground_truth``   ``activetrack.GroundTruth``  cycle, when the simulator knows the truth
``/activetrack/depth``, ``/rgb`` ``foxglove.RawImage``        cycle, only with ``include_images=True``
==============================  ===========================  ==========================================

Message log times are the frame time ``t`` in nanoseconds. JSON has no NaN or infinity: such
values are written as ``null`` and read back as NaN. A metadata record ``activetrack`` holds the
configuration when the writer was given one.

Data-loss bound: records are kept in an in-memory chunk which a background thread writes out
(``Writer.flush``) every ``flush_interval_s`` (0.5 s), so a killed process loses at most the last
second of cycles; :func:`read_run` reads a file that has no summary (the writer never finished) or
ends in a torn record, and flags it as ``truncated``.
"""

from ._command import main as main
from ._format import TOPICS as TOPICS
from ._reader import FrameRecord as FrameRecord
from ._reader import GroundTruthRecord as GroundTruthRecord
from ._reader import OperatorRecord as OperatorRecord
from ._reader import ParticleRecord as ParticleRecord
from ._reader import RunRecord as RunRecord
from ._reader import SnapshotRecord as SnapshotRecord
from ._reader import metrics_of_run as metrics_of_run
from ._reader import read_run as read_run
from ._reader import records_for_metrics as records_for_metrics
from ._writer import RunLogOptions as RunLogOptions
from ._writer import RunLogWriter as RunLogWriter
from ._writer import make_listener as make_listener
