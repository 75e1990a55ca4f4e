"""Simulated flexible torque-controlled joint: plant, drive, sensors, controller, offline run."""
