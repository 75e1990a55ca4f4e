"""Plant core of the flexible joint (thesis 4.1): inverter, BLDC, mechanics, friction.

Pure numpy/numba; never imports rclpy.  :mod:`joint_sim.plant.core` assembles the pieces into the
fast (PWM-rate) step and the per-control-period advance.
"""
