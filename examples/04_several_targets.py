"""04: several targets: a bottle and a mug tracked at once, the robot serving one at a time.

Every frame updates each target's filter and context belief; at each replanning point the agent
chooses which target to serve (tracker.attention). Prints every switch of the served target and
every target lost for good, then each target's criteria and the trial's over them.
Run: python examples/04_several_targets.py [value|turns]
"""

import sys

from hsr_bridge.evaluation import with_budget
from hsr_bridge.sim import SimulatedHSR, load_scenario, load_world, track_world_targets
from tracker import TrackerConfig
from tracker.agent import TrackerAgent
from tracker.metrics import CycleRecord, TrialScorer, overall_metrics

attention = sys.argv[1] if len(sys.argv) > 1 else "value"
scenario = load_scenario("two_targets")                       # the crate hides the bottle; a person takes the mug
world = load_world(scenario.world)                            # lab_two_targets: [[targets]] bottle and mug
config = track_world_targets(with_budget(TrackerConfig(), "trials").replace(targets__attention=attention), world)
robot = SimulatedHSR(world, scenario, config, seed=0)
agent = TrackerAgent(config, world=world.world_map(), seed=0)
scorers = {name: TrialScorer() for name in config.targets.names}

while robot.time < 60.0:
    snapshot = agent.step(robot.observe())
    robot.command(snapshot.command)
    truth = robot.ground_truth()
    for part in snapshot.targets:                             # each target's part of the cycle
        scorers[part.name].add(CycleRecord.from_snapshot(part, truth.of_target(part.name)))
    for note in snapshot.events:
        if note.startswith("serving") or "Irrecoverable" in note:
            print(f"t={snapshot.t:5.1f} s  {note}")

per_target = {name: s.metrics().as_dict() for name, s in scorers.items()}
for name, m in per_target.items():
    sr = "n/a" if m["success_ratio"] is None else f"{m['success_ratio']:.2f}"
    print(f"{name:>7}: TR {m['tracking_ratio']:.2f}  SR per loss {sr}")
print(f"overall: TR {overall_metrics(per_target)['tracking_ratio']:.2f} (the mean over the targets)")
