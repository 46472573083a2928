"""02: one simulated episode, headless: the agent loop against the built-in HSR simulator.

Prints a line whenever the believed context or the action changes, then the paper's criteria.
Run: python examples/02_headless_episode.py [scenario] [method]
"""

import sys

import numpy as np

from hsr_bridge.sim import SimulatedHSR, load_scenario, load_world
from tracker import Context, TrackerConfig
from tracker.agent import TrackerAgent

scenario_name = sys.argv[1] if len(sys.argv) > 1 else "occlusion"
method = sys.argv[2] if len(sys.argv) > 2 else "despot"
config = TrackerConfig()
scenario = load_scenario(scenario_name)
world = load_world(scenario.world)
robot = SimulatedHSR(world, scenario, config, seed=0)          # implements tracker.robot.Robot
agent = TrackerAgent(config, world=world.world_map(), seed=0, method=method)

last = None
while robot.time < 40.0:
    frame = robot.observe()                                    # camera frame, detections, q
    snapshot = agent.step(frame)                               # one cycle of the tracker
    robot.command(snapshot.command)                            # base twist + head goals
    action = "none" if snapshot.action is None else snapshot.action.name
    state = (Context(int(np.argmax(snapshot.context_belief))).name, action)
    if state != last:
        truth = robot.ground_truth()
        print(f"t={frame.t:5.1f} s  believes {state[0]:<13} action {state[1]:<11} target truly {truth.target_status}")
        last = state
