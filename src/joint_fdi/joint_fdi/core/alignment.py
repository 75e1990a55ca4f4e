"""Communication checks and sample alignment: messages in arrival order -> aligned samples.

Every message is ``(group, stamp_ns, values)``.  Its stamp puts it into slot
``k = round(stamp / period)`` of the sample grid.  A slot is *released* (handed to the FDI core)
once every expected group has delivered for it; or when each group still missing has moved on
(delivered slot k + 2 or later: its message for k was dropped -- one sample of reordering is
tolerated); or once a message ``window`` newer has arrived (a silent stream, a stalled
delivery); or at :meth:`Aligner.flush`.  So a dropped message delays its sample by two samples,
a silent stream (cable break) every sample by the window.  Slots are released in order; an
empty slot in between is released too (all groups missing).

Checked and counted per group (never fed to the model residuals -- a group that is not valid in
a sample is held by the core and the residuals using it are not evaluated):

- ``missing``: no message for a released slot (gap, drop, cable break);
- ``non_finite``: a message with NaN/inf values (the sample is invalid);
- ``late``: a message for a slot already released (arrived after the window);
- ``duplicate``: a second message for the same slot (a stale repeat of an old stamp lands here
  or in ``late``);
- ``out_of_order``: a message older than the previous one of its group (still used if in time);
- ``delayed``: a message that arrived after messages two or more samples newer (used, but
  flagged in the sample's communication code): a delay fault, or transport jitter (a loaded
  machine stalls one topic's delivery by tens of ms now and then).

The same class runs in the FDI node (arrival order) and in the offline replay (bag order), so the
two produce the same samples from the same message sequence.
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np
from numpy.typing import NDArray

from joint_fdi.core.recording import (
    COMM_DELAYED, COMM_EVENTS, COMM_MISSING, COMM_NONFINITE, COMM_OK,
)
from joint_fdi.core.signals import G_SW, GROUP_INPUTS, GROUP_NAMES, N_GROUPS, N_IN


class AlignError(ValueError):
    """A message cannot be aligned (unknown group, wrong number of values, bad stamp)."""


@dataclass
class Sample:
    """One released slot: time, inputs, validity and communication code per group."""

    k: int
    t: float
    u: NDArray[np.float64]
    valid: NDArray[np.uint8]
    code: NDArray[np.int8]
    #: the switching group's per-PWM duties (leg-major), if its message carried them
    trace: NDArray[np.float64] | None = None


class Aligner:
    """Align messages of several streams by stamp onto a uniform sample grid."""

    def __init__(self, period_s: float, window_s: float, expected: tuple | None = None) -> None:
        if not (period_s > 0.0 and math.isfinite(period_s)):
            raise AlignError(f'period must be > 0 s, got {period_s!r}')
        if not (window_s >= 0.0 and math.isfinite(window_s)):
            raise AlignError(f'window must be >= 0 s, got {window_s!r}')
        self.period_ns = int(round(period_s * 1e9))
        self.window = max(1, int(math.ceil(window_s / period_s - 1e-9)))
        self.fixed_expected = expected is not None
        self.expected: set[int] = set()
        for g in expected or ():
            self.expected.add(GROUP_NAMES.index(g) if isinstance(g, str) else int(g))
        self.counts = {GROUP_NAMES[g]: {e: 0 for e in COMM_EVENTS} for g in range(N_GROUPS)}
        self._slots: dict[int, dict[int, tuple]] = {}
        self._next: int | None = None          # next slot to release
        self._newest = -1                       # newest slot index seen
        self._last_k = [-(1 << 62)] * N_GROUPS  # last slot per group (order check)
        self._hold = np.zeros(N_IN)
        self._delayed: dict[int, set] = {}

    def push(self, group: int, stamp_ns: int, values) -> list[Sample]:
        """Add one message; returns the samples it released (possibly none)."""
        if not 0 <= group < N_GROUPS:
            raise AlignError(f'unknown group index {group!r}')
        ins = GROUP_INPUTS[group]
        extra = len(values) - len(ins)
        if extra != 0 and not (group == G_SW and extra > 0 and extra % 3 == 0):
            raise AlignError(f'group {GROUP_NAMES[group]} carries {len(ins)} values'
                             f'{" (+ a duty trace of 3 x S)" if group == G_SW else ""}, '
                             f'got {len(values)}')
        k = (int(stamp_ns) + self.period_ns // 2) // self.period_ns
        name = GROUP_NAMES[group]
        if not self.fixed_expected:
            self.expected.add(group)
        if self._next is None:
            self._next = k
        if k < self._next:
            self.counts[name]['late'] += 1
            return []
        if k < self._last_k[group]:
            # used, but the sample says its message came late (as ``delayed``)
            self.counts[name]['out_of_order'] += 1
            self._delayed.setdefault(k, set()).add(group)
        self._last_k[group] = max(self._last_k[group], k)
        slot = self._slots.setdefault(k, {})
        if group in slot:
            self.counts[name]['duplicate'] += 1
        else:
            slot[group] = tuple(map(float, values))
            if self._newest >= k + 2:
                self.counts[name]['delayed'] += 1
                self._delayed.setdefault(k, set()).add(group)
        self._newest = max(self._newest, k)
        return self._release(flush=False)

    def flush(self) -> list[Sample]:
        """Release every slot still waiting (end of the recording)."""
        return self._release(flush=True)

    def _complete(self, k: int) -> bool:
        slot = self._slots.get(k)
        return slot is not None and all(g in slot for g in self.expected)

    def _ready(self, k: int) -> bool:
        """Slot ``k`` can go: complete, a window passed, or each missing group moved on."""
        slot = self._slots.get(k, {})
        if all(g in slot for g in self.expected) or self._newest >= k + self.window:
            return True
        return all(g in slot or self._last_k[g] >= k + 2 for g in self.expected)

    def _release(self, flush: bool) -> list[Sample]:
        out: list[Sample] = []
        if self._next is None:
            return out
        while self._next <= self._newest:
            k = self._next
            if not (flush or self._ready(k)):
                break
            out.append(self._emit(k))
            self._next = k + 1
        return out

    def _emit(self, k: int) -> Sample:
        slot = self._slots.pop(k, {})
        delayed = self._delayed.pop(k, ())
        u = self._hold.copy()
        valid = np.zeros(N_GROUPS, dtype=np.uint8)
        code = np.full(N_GROUPS, COMM_MISSING, dtype=np.int8)
        trace = None
        for g in range(N_GROUPS):
            vals = slot.get(g)
            if vals is None:
                if g in self.expected:
                    self.counts[GROUP_NAMES[g]]['missing'] += 1
                continue
            n_in = len(GROUP_INPUTS[g])
            if not all(math.isfinite(v) for v in vals[:n_in]):
                code[g] = COMM_NONFINITE
                self.counts[GROUP_NAMES[g]]['non_finite'] += 1
                continue
            for i, v in zip(GROUP_INPUTS[g], vals):
                u[i] = v
            if len(vals) > n_in:
                trace = np.array(vals[n_in:], dtype=np.float64)
            valid[g] = 1
            code[g] = COMM_DELAYED if g in delayed else COMM_OK
        self._hold = u
        return Sample(k=k, t=k * self.period_ns * 1e-9, u=u, valid=valid, code=code,
                      trace=trace)

    def summary(self) -> dict:
        """Event counts of the groups that were expected."""
        return {GROUP_NAMES[g]: dict(self.counts[GROUP_NAMES[g]]) for g in sorted(self.expected)}


def stack_samples(samples: list[Sample]) -> dict:
    """Released samples as arrays: ``k``, ``t``, ``u``, ``valid``, ``code`` and ``trace``.

    ``trace`` is (n, width) with the widest trace the samples carried (a
    sample without one, or with another width, is NaN), or None if none had a trace.
    """
    n = len(samples)
    out = {'k': np.fromiter((x.k for x in samples), np.int64, n),
           't': np.fromiter((x.t for x in samples), np.float64, n),
           'u': np.stack([x.u for x in samples]) if n else np.zeros((0, N_IN)),
           'valid': (np.stack([x.valid for x in samples]) if n
                     else np.zeros((0, N_GROUPS), np.uint8)),
           'code': (np.stack([x.code for x in samples]) if n
                    else np.zeros((0, N_GROUPS), np.int8)),
           'trace': None}
    widths = {x.trace.shape[0] for x in samples if x.trace is not None}
    if widths:
        width = max(widths)
        trace = np.full((n, width), np.nan)
        for i, x in enumerate(samples):
            if x.trace is not None and x.trace.shape[0] == width:
                trace[i] = x.trace
        out['trace'] = trace
    return out
