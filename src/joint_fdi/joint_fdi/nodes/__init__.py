"""The ROS 2 nodes of joint_fdi: the live FDI (``fdi``) and the recording player (``play``)."""
