"""A recording as the FDI sees it: inputs on a uniform sample grid, one validity flag per group.

Every source -- a bag of the joint graph, a foreign rosbag2 bag through a topic mapping, a CSV
log, an offline simulation -- is turned into a :class:`Recording`; the FDI core runs on that.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from joint_fdi.core.signals import GROUP_INPUTS, GROUP_NAMES, INPUT_NAMES, N_GROUPS, N_IN

#: per group and sample: why a sample is not valid
COMM_OK, COMM_MISSING, COMM_NONFINITE, COMM_DELAYED = 0, 1, 2, 3
COMM_EVENTS = ('missing', 'non_finite', 'late', 'duplicate', 'out_of_order', 'delayed')


class RecordingError(ValueError):
    """A recording is malformed (shapes, time base); the message names the problem."""


@dataclass
class Recording:
    """Inputs ``u`` (n, N_IN) at times ``t`` (n,), validity (n, N_GROUPS), available groups."""

    t: NDArray[np.float64]
    u: NDArray[np.float64]
    valid: NDArray[np.uint8]
    groups: tuple
    source: str = ''
    #: per group name: counts of COMM_EVENTS
    comm: dict = field(default_factory=dict)
    #: per-sample communication state per group (COMM_* codes), same shape as ``valid``
    comm_code: NDArray[np.int8] | None = None
    #: anything else the source carried (e.g. true signals of a simulation), by name: per-sample
    #: arrays (first axis the samples) or plain values (strings, numbers) kept as they are
    extra: dict = field(default_factory=dict)
    #: (n, 3 S): the drive's duties of each of the S PWM periods of a sample, leg-major (the
    #: switching states); None when the source has none, NaN rows where a sample lacks it
    trace: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        n = self.t.shape[0]
        if self.u.shape != (n, N_IN):
            raise RecordingError(f'inputs must have shape ({n}, {N_IN}), got {self.u.shape}')
        if self.valid.shape != (n, N_GROUPS):
            raise RecordingError(f'validity must have shape ({n}, {N_GROUPS}), '
                                 f'got {self.valid.shape}')
        if n > 1 and not np.all(np.diff(self.t) > 0):
            i = int(np.flatnonzero(np.diff(self.t) <= 0)[0])
            raise RecordingError(f'time must increase: t[{i + 1}] = {self.t[i + 1]!r} after '
                                 f't[{i}] = {self.t[i]!r}')
        unknown = set(self.groups) - set(GROUP_NAMES)
        if unknown:
            raise RecordingError(f'unknown signal group {sorted(unknown)[0]!r}')
        if self.comm_code is None:
            self.comm_code = np.where(self.valid.astype(bool), COMM_OK,
                                      COMM_MISSING).astype(np.int8)
        for g in self.groups:
            self.comm.setdefault(g, {e: 0 for e in COMM_EVENTS})
        if self.trace is not None and (self.trace.ndim != 2 or self.trace.shape[0] != n
                                       or self.trace.shape[1] % 3):
            raise RecordingError(f'duty trace must have shape ({n}, 3 S), got {self.trace.shape}')

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.t.shape[0])

    def signal(self, name: str) -> NDArray[np.float64]:
        """One input column by name (NaN where its group was not valid)."""
        i = INPUT_NAMES.index(name)
        g = next(g for g, ins in GROUP_INPUTS.items() if i in ins)
        return np.where(self.valid[:, g].astype(bool), self.u[:, i], np.nan)

    def slice(self, start: int, stop: int) -> Recording:
        """Samples ``start:stop`` as a new recording."""
        return Recording(t=self.t[start:stop], u=self.u[start:stop],
                         valid=self.valid[start:stop], groups=self.groups, source=self.source,
                         comm_code=self.comm_code[start:stop],
                         extra={k: v[start:stop] if isinstance(v, np.ndarray) else v
                                for k, v in self.extra.items()},
                         trace=None if self.trace is None else self.trace[start:stop])


def from_signals(t: NDArray[np.float64], signals: Mapping[str, NDArray[np.float64]],
                 source: str = '', extra: Mapping | None = None,
                 trace: NDArray[np.float64] | None = None) -> Recording:
    """A recording from named input columns (INPUT_NAMES); NaN marks a missing sample.

    A group is available when all its inputs are given; a sample of it is valid where all its
    inputs are finite.
    """
    t = np.asarray(t, dtype=np.float64)
    n = t.shape[0]
    unknown = sorted(set(signals) - set(INPUT_NAMES))
    if unknown:
        raise RecordingError(f'unknown input signal {unknown[0]!r} (known: {INPUT_NAMES})')
    u = np.zeros((n, N_IN))
    valid = np.zeros((n, N_GROUPS), dtype=np.uint8)
    code = np.full((n, N_GROUPS), COMM_MISSING, dtype=np.int8)
    groups = []
    comm = {}
    for g, ins in GROUP_INPUTS.items():
        names = [INPUT_NAMES[i] for i in ins]
        if not all(nm in signals for nm in names):
            partial = [nm for nm in names if nm in signals]
            if partial:
                raise RecordingError(f'group {GROUP_NAMES[g]} needs {names}, got only {partial}')
            continue
        cols = []
        for i, nm in zip(ins, names):
            col = np.asarray(signals[nm], dtype=np.float64)
            if col.shape != (n,):
                raise RecordingError(f'signal {nm} must have shape ({n},), got {col.shape}')
            cols.append(col)
            u[:, i] = np.where(np.isfinite(col), col, 0.0)
        ok = np.all(np.isfinite(np.stack(cols)), axis=0)
        valid[:, g] = ok
        code[:, g] = np.where(ok, COMM_OK, COMM_MISSING)
        groups.append(GROUP_NAMES[g])
        comm[GROUP_NAMES[g]] = {e: 0 for e in COMM_EVENTS}
        comm[GROUP_NAMES[g]]['missing'] = int(n - ok.sum())
    return Recording(t=t, u=u, valid=valid, groups=tuple(groups), source=source, comm=comm,
                     comm_code=code, extra=dict(extra or {}),
                     trace=None if trace is None else np.asarray(trace, dtype=np.float64))
