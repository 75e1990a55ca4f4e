"""This directory is a complete, installable ament_python package (manifest, setup, scripts)."""
from pathlib import Path

from joint_msgs_py.testing.package_checks import package_tests

globals().update(package_tests(Path(__file__).resolve().parents[1]))
