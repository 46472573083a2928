"""03: plug in your own robot. Anything with observe() -> Frame and command(Command) will do;
here a tiny robot that stands still and sees the target at a fixed place, and the dashboard-free
runner drives it for a few cycles. It prints what the tracker believes and explains the command it
sends the robot.

Run: python examples/03_your_own_robot.py
"""

from tracker import CameraIntrinsics, Command, Detection, Frame, RobotConfiguration, TrackerConfig, WorldMap
from tracker.agent import TrackerAgent
from tracker.runner import AgentRunner


class StaticRobot:
    """A robot whose camera always sees the target at (2, 0, 0.9) in the middle of the image."""

    def __init__(self) -> None:
        self.t = 0.0
        self.commands: list[Command] = []
        self.intrinsics = CameraIntrinsics.from_fov(160, 120)

    def observe(self) -> Frame:
        self.t += 0.1
        target = Detection("target", bbox=(76, 50, 84, 70), score=0.9, point=(2.0, 0.0, 0.9))
        return Frame(t=self.t, q=RobotConfiguration(), intrinsics=self.intrinsics, detections=(target,))

    def command(self, command: Command) -> None:
        self.commands.append(command)


config = TrackerConfig()
robot = StaticRobot()
agent = TrackerAgent(config, world=WorldMap(), seed=0, method="despot")
runner = AgentRunner(robot, agent)
snapshot = runner.run(cycles=20)
print("estimate", snapshot.estimate.round(2), "(the target is at [2, 0, 0.9])")
print("context belief (Visible, Occluded, Disappearance, Irrecoverable)", snapshot.context_belief.round(3),
      "-> action", snapshot.action.name)

# What the robot is asked to do: a Command is a base twist in the base frame (x forward, y left)
# and head joint goals, already clamped to config.limits by the safety layer. Every cycle sends one;
# a real robot turns it into its own messages (the HSR bridge: a Twist on cmd_vel and a
# JointTrajectory for the head). This robot ignores it, so the last command is like the first.
cmd = robot.commands[-1]
ex, lim = config.executor, config.limits
print(f"last command, {len(robot.commands)} sent:")
print(f"  vx = {cmd.vx:+.3f} m/s forward: Track keeps the base executor.track_distance = {ex.track_distance} m "
      f"from the target (+- {ex.track_distance_tolerance} m); it is 2 m away, so the base drives towards it, "
      f"at most limits.base_linear_velocity = {lim.base_linear_velocity} m/s")
print(f"  vy = {cmd.vy:+.3f} m/s left, wz = {cmd.wz:+.3f} rad/s yaw rate: the target is straight ahead, so next to none")
print(f"  pan = {cmd.pan:+.3f} rad, tilt = {cmd.tilt:+.3f} rad: head joint goals that point the camera at the "
      "estimate (positive pan turns left, negative tilt looks down)")
