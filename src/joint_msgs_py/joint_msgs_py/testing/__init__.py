"""Test helpers shared by the workspace's packages (imported by tests only)."""
