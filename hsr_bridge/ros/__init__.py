"""ROS 2 (Jazzy) side of activetrack: the HSR robot node, the fake HSR, the tracker's state topics,
parameters, decoding.

Only the modules that talk to ROS (``ros_robot``, ``fake_hsr``, ``state_topics``) import rclpy, and
only when they are imported; ``decoding`` and ``params`` work without a ROS installation.
"""
