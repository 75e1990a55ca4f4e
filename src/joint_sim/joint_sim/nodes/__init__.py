"""ROS 2 nodes of the joint: each one small file wiring topics, parameters and timers to a core."""
