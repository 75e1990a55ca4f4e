"""Bring-up of the joint graph: the launcher, the launch file and the graph benchmarks."""
