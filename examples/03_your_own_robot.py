"""03: plug in your own robot. Anything with observe() -> Frame and command(Command) will do;
here a tiny robot that stands still and sees the target at a fixed place, and the dashboard-free
runner drives it for a few cycles.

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


robot = StaticRobot()
agent = TrackerAgent(TrackerConfig(), world=WorldMap(), seed=0, method="despot")
runner = AgentRunner(robot, agent)
snapshot = runner.run(cycles=20)
print("estimate", snapshot.estimate.round(2), "belief", snapshot.context_belief.round(3), "action", snapshot.action.name)
print("last command", robot.commands[-1])
