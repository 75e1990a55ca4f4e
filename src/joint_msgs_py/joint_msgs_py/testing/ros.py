"""ROS helpers of the tests: a private rclpy context on a test's own domain, bounded spinning."""
from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
import time

import rclpy
from rclpy.context import Context
from rclpy.executors import Executor

SPIN_STEP_S = 0.05


@contextmanager
def private_context(domain_id: int) -> Iterator[Context]:
    """Yield an initialised rclpy context of its own on ROS domain ``domain_id``; shut it down."""
    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)


def spin_until(executor: Executor, cond: Callable[[], bool], timeout_s: float) -> bool:
    """Spin ``executor`` until ``cond()`` holds or ``timeout_s`` passed; return ``cond()``."""
    deadline = time.monotonic() + timeout_s
    while not cond() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=SPIN_STEP_S)
    return cond()
