"""ROS 2 nodes of joint_faults."""
