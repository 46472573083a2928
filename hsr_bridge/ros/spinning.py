"""A node with its own rclpy context, spun on a daemon thread: for observers beside a run.

The Stop bench and the DDS tests watch ``cmd_vel`` from a process of their own, on a domain of
their own, without touching the global rclpy context that the code under test may use::

    node = SpinningNode("stop_latency", domain_id=42)
    node.node.create_subscription(Twist, "/omni_base_controller/cmd_vel", on_twist, qos_profile_sensor_data)
    ...
    node.close()

Subscriptions made after construction are served: the executor picks them up on its next wait.
"""

from __future__ import annotations

import os
import threading
from typing import Any

__all__ = ["SpinningNode", "spin_quietly"]


def spin_quietly(executor: Any) -> None:
    """``executor.spin()``, returning quietly when a shutdown interrupts it."""
    try:
        executor.spin()
    except Exception:  # shutdown while spinning
        pass


class SpinningNode:
    """An rclpy node named ``{name}_{pid}`` in a fresh context on ``domain_id``, spun in a thread.

    Args:
        name: node name prefix (the process id is appended, so parallel runs do not clash).
        domain_id: the ROS_DOMAIN_ID of the context.
    """

    def __init__(self, name: str, *, domain_id: int) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=int(domain_id), signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(f"{name}_{os.getpid()}", context=self.context)
        self._executor = SingleThreadedExecutor(context=self.context)
        self._executor.add_node(self.node)
        self._thread = threading.Thread(target=spin_quietly, args=(self._executor,), name=f"{name}-spin", daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Stop spinning, destroy the node and shut the context down."""
        import rclpy

        self._executor.shutdown(timeout_sec=1.0)
        self._thread.join(timeout=2.0)
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)
