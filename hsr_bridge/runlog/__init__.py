"""The run log: every cycle's inputs and outputs in an MCAP file, and ``activetrack metrics RUN.mcap``.

Three parts: the writer (:class:`RunLogWriter`, :func:`make_listener`), the reader (:func:`read_run`
and its records, :func:`metrics_of_run`) and the command (:func:`main`); the format they share is in
``_format``.

The file has the ``ros2`` profile. The standard channels are ROS 2 messages in CDR with ``ros2msg``
schemas (the Jazzy definitions ship in ``msg/``: no ROS installation is needed to write or read them),
so rosbag2 and Foxglove decode them without plug-ins; the tracker's own records are JSON with a JSON
Schema. One message per cycle unless said otherwise; every stamp and log time is the frame time ``t``:

===============================  ==============================================  ===============================
topic                            type (encoding)                                 frame: content
===============================  ==============================================  ===============================
``/activetrack/snapshot``        ``activetrack.Snapshot`` (JSON)                 ``odom``: belief, estimate,
                                                                                 action, command, occluders...
``/activetrack/frame``           ``activetrack.Frame`` (JSON)                    ``odom``: q, intrinsics,
                                                                                 detections, laser scan (base)
``/activetrack/operator``        ``activetrack.OperatorEvent`` (JSON)            operator input, when given
``/activetrack/ground_truth``    ``activetrack.GroundTruth`` (JSON)              ``map`` (``target_position``);
                                                                                 ``odom`` (in ``data``: the
                                                                                 ``target_position_odom``), when
                                                                                 the truth is known
``/activetrack/command``         ``geometry_msgs/msg/Twist`` (CDR)               ``base_footprint``: base twist
                                                                                 sent (after safety)
``/activetrack/odom``            ``nav_msgs/msg/Odometry`` (CDR)                 ``odom`` -> ``base_footprint``:
                                                                                 q's base pose (twist zero)
``/activetrack/joint_states``    ``sensor_msgs/msg/JointState`` (CDR)            ``head_pan_joint``,
                                                                                 ``head_tilt_joint`` of q
``/activetrack/estimate``        ``geometry_msgs/msg/PoseWithCovarianceStamped`` ``odom``: target estimate, xyz
                                 (CDR)                                           covariance of the particles
``/activetrack/particles``       ``sensor_msgs/msg/PointCloud2`` (CDR)           ``odom``: float32 x y z weight,
                                                                                 decimated (``RunLogOptions``)
``/activetrack/markers``         ``visualization_msgs/msg/MarkerArray`` (CDR)    ``odom``: DELETEALL, occluders
                                                                                 (CUBE, SPHERE), q* (ARROW)
``/activetrack/camera_info``     ``sensor_msgs/msg/CameraInfo`` (CDR)            ``head_rgbd_sensor_rgb_frame``,
                                                                                 with each frame
``/activetrack/rgb``             ``sensor_msgs/msg/CompressedImage`` (CDR)       the same frame: lossless PNG,
                                                                                 only with ``include_images``
``/activetrack/depth``           ``sensor_msgs/msg/Image`` (CDR)                 the same frame: ``16UC1`` mm,
                                                                                 only with ``include_images``
``/activetrack/camera_preview``  ``sensor_msgs/msg/CompressedImage`` (CDR)       a small JPEG of the frame, a few
                                                                                 a second, only without
                                                                                 ``include_images`` (may show
                                                                                 people; ``camera_preview=False``)
===============================  ==============================================  ===============================

JSON has no NaN or infinity: such values are written as ``null`` and read back as NaN. A metadata
record ``activetrack`` holds the format (``activetrack run log 2``), whether images were logged, and
the configuration when the writer was given one. :func:`read_run` also reads the first format
(``activetrack run log 1``), where every channel was JSON.

Data-loss bound: records are kept in an in-memory chunk which a background thread writes out
(``Writer.flush``) every ``flush_interval_s`` (0.5 s), so a killed process loses at most the last
second of cycles; :func:`read_run` reads a file that has no summary (the writer never finished) or
ends in a torn record, and flags it as ``truncated``.

Rotation: a long run is written in parts, each a complete MCAP file: ``run.mcap``, then ``run.001.mcap``,
``run.002.mcap``... beside it (:func:`part_path`), a new one between two cycles once a part holds
``RunLogOptions.part_max_bytes`` (256 MiB) or spans ``part_max_s`` (an hour) of log time; every part
has the channels and the ``activetrack`` metadata, with its number (``part``) and the run's
``run_id``. ``keep_parts`` (default 0: all) deletes the oldest beyond that many. :func:`read_run`,
``activetrack metrics`` and ``activetrack replay`` given ``run.mcap`` read every part of that run in
order, as one run (:func:`run_parts`); a part's own name (``run.002.mcap``) reads that part alone.

Only the writer's background thread (and ``close``) writes to disk: a cycle's records are encoded into
memory, so a slow or stuck disk never holds up the agent loop.

Write failures: when the log cannot be written (disk full, the file or its folder removed, permission
lost when a new part is created), the writer logs one error line (path, OS reason), sets
``RunLogWriter.failed``, calls its ``on_failure`` callbacks and drops later records; the caller (the
agent loop) never sees an exception, and the file is cut back to its last complete flush, so that
it reads, as truncated, up to there. ``RunLogOptions.stop_on_failure`` (``--stop-on-log-failure``
on ``demo`` and ``run``) makes those commands stop the robot and exit with status 1 instead.
"""

from ._command import main as main
from ._format import TOPICS as TOPICS
from ._reader import FrameRecord as FrameRecord
from ._reader import GroundTruthRecord as GroundTruthRecord
from ._reader import ImageRecord as ImageRecord
from ._reader import OperatorRecord as OperatorRecord
from ._reader import ParticleRecord as ParticleRecord
from ._reader import RunRecord as RunRecord
from ._reader import SnapshotRecord as SnapshotRecord
from ._reader import metrics_of_run as metrics_of_run
from ._reader import read_run as read_run
from ._reader import records_for_metrics as records_for_metrics
from ._reader import target_names as target_names
from ._writer import RunLogError as RunLogError
from ._writer import RunLogOptions as RunLogOptions
from ._writer import RunLogWriter as RunLogWriter
from ._writer import make_listener as make_listener
from ._writer import part_path as part_path
from ._writer import run_parts as run_parts
