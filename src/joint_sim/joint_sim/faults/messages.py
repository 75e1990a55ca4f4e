"""Message and command faults: what each sensor topic delivers, late or missing commands."""
from __future__ import annotations

from collections import deque

import numpy as np

from joint_faults.catalogue import KINDS, FaultSpec
from joint_faults.schedule import Schedule, level
from joint_sim.faults.common import TOPIC_SLOTS, seeded_rng


class CommFaults:
    """Message faults on the sensor topics: what is delivered in each period."""

    def __init__(self, dt_s: float, schedule: Schedule | None = None) -> None:
        self.dt = dt_s
        self.schedule = schedule or Schedule()
        self._queue: dict[str, deque] = {t: deque() for t in TOPIC_SLOTS}
        self._last: dict[str, tuple] = {}
        self._stale: dict[str, tuple] = {}
        self._held: dict[str, tuple | None] = {}
        self._rngs: dict[str, np.random.Generator] = {}

    def set_schedule(self, schedule: Schedule) -> None:
        self.schedule = schedule

    def _fault(self, topic: str, t: float) -> FaultSpec | None:
        for spec in self.schedule.faults:
            if spec.target == topic and KINDS[spec.kind].acts_in == 'comm' and \
                    level(spec, t) > 0.0:
                return spec
        return None

    def deliver(self, k: int, t: float, topic: str, sample: tuple) -> list[tuple]:
        """Messages of ``topic`` to deliver in period ``k``: ``[(stamp_k, values), ...]``.

        ``sample`` is this period's message content (its stamp is ``k``), in delivery order.
        """
        spec = self._fault(topic, t)
        queue = self._queue[topic]
        out: list[tuple] = []
        kind = spec.kind if spec is not None else None
        if kind != 'msg_stale':
            self._stale.pop(topic, None)
        if kind != 'msg_reorder' and self._held.get(topic) is not None:
            out.append(self._held[topic])       # a pair cut short by the fault's end
            self._held[topic] = None
        msg = (k, sample)
        if kind == 'cable_break':
            msg = None
        elif kind == 'msg_drop':
            rng = self._rngs.setdefault(spec.id, seeded_rng(spec, 3))
            if rng.random() < spec.magnitude:
                msg = None
        elif kind == 'msg_stale':
            if topic not in self._stale:
                self._stale[topic] = self._last.get(topic, msg)
            msg = self._stale[topic]
        elif kind == 'msg_reorder':
            held = self._held.get(topic)
            if held is None:
                self._held[topic] = msg
                msg = None
            else:
                out.append(msg)
                msg = held
                self._held[topic] = None
        delay = max(1, round(spec.magnitude / self.dt)) if kind == 'msg_delay' else 0
        if msg is not None:
            queue.append((k + delay, msg))
        if queue and queue[0][0] <= k:
            due = [item for item in queue if item[0] <= k]
            due.sort(key=lambda item: item[0])      # stable: in sending order per due time
            out.extend(m for _, m in due)
            kept = [item for item in queue if item[0] > k]
            queue.clear()
            queue.extend(kept)
        if out:
            self._last[topic] = out[-1]
        return out


class CommandFaults:
    """Late or missing controller commands, as the drive receives them."""

    def __init__(self, dt_s: float, schedule: Schedule | None = None) -> None:
        self.dt = dt_s
        self.schedule = schedule or Schedule()
        self._history: deque = deque(maxlen=100001)
        self._applied = 0.0

    def set_schedule(self, schedule: Schedule) -> None:
        self.schedule = schedule

    def apply(self, k: int, t: float, tau: float) -> float:
        """The torque the drive applies in period ``k`` when the controller sent ``tau``."""
        self._history.append(tau)
        for spec in self.schedule.faults:
            if spec.target != 'command' or level(spec, t) <= 0.0:
                continue
            if spec.kind == 'command_missing':
                return self._applied
            if spec.kind == 'command_late':
                d = max(1, round(spec.magnitude / self.dt))
                if len(self._history) > d:
                    self._applied = self._history[-1 - d]
                return self._applied
        self._applied = tau
        return tau
