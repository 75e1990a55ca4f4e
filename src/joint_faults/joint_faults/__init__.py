"""Fault injection: fault specs, time profiles, effects; nodes/ will hold the injection service."""
