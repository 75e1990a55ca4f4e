"""The Aligner's output for stamp-sorted messages, computed with array operations.

:func:`align_sorted` gives what :class:`joint_fdi.core.alignment.Aligner` releases when the
messages are pushed in stamp order (as :func:`joint_fdi.io.sources.read_source` does); the
vectorized graph-bag path (:mod:`joint_fdi.io.fast_bag`) uses it.

The end of a recording is not a communication loss: :func:`end_slot` finds where a recording
ended (or was cut) -- the earliest last slot of the groups that ran into the last alignment
window -- and both offline bag paths drop what lies after it, the partial samples the cut left,
before the alignment (:func:`trim_to_end` for :mod:`joint_fdi.io.fast_bag`, the same rule in
:func:`joint_fdi.io.sources.read_source` before it pushes to the Aligner).  A group whose
messages stop earlier than that window before the end keeps its missing samples (a real loss).
"""
from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from joint_fdi.core.recording import COMM_EVENTS, COMM_MISSING, COMM_NONFINITE, COMM_OK
from joint_fdi.core.signals import G_SW, GROUP_INPUTS, GROUP_NAMES, N_GROUPS, N_IN

__all__ = ['align_sorted', 'end_slot', 'slot_of', 'trim_to_end']


def slot_of(stamp_ns, period_ns: int):
    """The sample slot ``k`` of a stamp (ns; an int or an int64 array): the nearest grid point."""
    return (stamp_ns + period_ns // 2) // period_ns


def end_slot(last_slots: Iterable[int], window: int) -> int | None:
    """The last slot of a recording whose groups' last messages are in ``last_slots``.

    The groups whose last slot is within ``window`` slots (the alignment window) of the newest
    one ran to the end of the recording; it ends at the earliest of their last slots.  None if
    there is no group.
    """
    last = [int(k) for k in last_slots]
    if not last:
        return None
    newest = max(last)
    return min(k for k in last if k >= newest - window)


def trim_to_end(period_ns: int, window: int, expected: Iterable[int],
                events: Iterable[tuple[int, np.ndarray, np.ndarray, np.ndarray]]) -> list:
    """``events`` (as :func:`align_sorted` takes them) without the messages after the end.

    The end is :func:`end_slot` of the ``expected`` groups' last slots; other groups' events
    pass unchanged (the alignment ignores them).
    """
    evs = [(int(g), np.asarray(s, np.int64), o, v) for g, s, o, v in events]
    wanted = set(int(g) for g in expected)
    end = end_slot([slot_of(s, period_ns).max() for g, s, _o, _v in evs
                    if g in wanted and len(s)], window)
    if end is None:
        return evs
    out = []
    for g, s, o, v in evs:
        keep = slot_of(s, period_ns) <= end
        out.append((g, s[keep], np.asarray(o)[keep], np.asarray(v)[keep]))
    return out


@dataclass
class _Pushes:
    """One group's messages in push order."""

    group: int
    rank: np.ndarray       # (m,) global push rank
    slot: np.ndarray       # (m,) slot k of the stamp
    values: np.ndarray     # (m, n_values)
    first: np.ndarray      # (m,) bool: the first message of its slot

    def first_slots(self) -> tuple[np.ndarray, np.ndarray]:
        """The group's slots (rising) and the push rank of each one's first message."""
        return self.slot[self.first], self.rank[self.first]


@dataclass
class _Grid:
    """The slots from the first to the last message, and the push count."""

    k0: int
    n: int
    n_push: int

    @property
    def never(self) -> np.int64:
        """A push rank after every push."""
        return np.int64(self.n_push + 1)

    def slots(self) -> np.ndarray:
        return np.arange(self.k0, self.k0 + self.n)


def _empty(counts: dict) -> dict:
    return {'k': np.zeros(0, np.int64), 't': np.zeros(0), 'u': np.zeros((0, N_IN)),
            'valid': np.zeros((0, N_GROUPS), np.uint8),
            'code': np.zeros((0, N_GROUPS), np.int8), 'trace': None, 'counts': counts}


def _push_order(period_ns: int, evs: list) -> tuple[list[_Pushes], np.ndarray, _Grid]:
    """Per group its pushes, the slots of all pushes in push order, and the slot grid."""
    all_st = np.concatenate([s for _g, s, _o, _v in evs])
    all_or = np.concatenate([o for _g, _s, o, _v in evs])
    perm = np.lexsort((all_or, all_st))          # global push order: by (stamp, order)
    rank = np.empty(len(perm), np.int64)
    rank[perm] = np.arange(len(perm))
    all_k = (all_st + period_ns // 2) // period_ns
    k0, k1 = int(all_k.min()), int(all_k.max())
    pushes = []
    start = 0
    for g, s, _o, v in evs:
        m = len(s)
        r, kk = rank[start:start + m], all_k[start:start + m]
        start += m
        o = np.argsort(r, kind='stable')
        r, kk, v = r[o], kk[o], v[o]
        first = np.ones(m, bool)
        first[1:] = kk[1:] != kk[:-1]
        pushes.append(_Pushes(g, r, kk, v, first))
    return pushes, all_k[perm], _Grid(k0, k1 - k0 + 1, len(perm))


def _release(pushes: list[_Pushes], k_sorted: np.ndarray, grid: _Grid, window: int,
             all_expected: bool) -> np.ndarray:
    """Per slot the push rank at which the Aligner releases it (see :func:`align_sorted`)."""
    never = grid.never
    # completion: the last of the groups' first pushes for the slot
    complete = np.zeros(grid.n, np.int64) if all_expected else np.full(grid.n, never)
    for p in pushes:
        ks, rs = p.first_slots()
        fr = np.full(grid.n, never, np.int64)
        fr[ks - grid.k0] = rs
        np.maximum(complete, fr, out=complete)
    # the first push of a message of slot >= k + window
    w = np.searchsorted(k_sorted, grid.slots() + window, side='left').astype(np.int64)
    w[w >= grid.n_push] = never
    # every group delivered k or moved on: the first of its push for k and its first push of a
    # slot >= k + 2 (in stamp order the former comes first where it exists)
    moved = np.zeros(grid.n, np.int64) if all_expected else np.full(grid.n, never)
    for p in pushes:
        ks, rs = p.first_slots()
        j = np.searchsorted(ks, grid.slots() + 2, side='left')
        on = np.where(j < len(ks), rs[np.minimum(j, len(ks) - 1)], never)
        on[ks - grid.k0] = rs                     # delivered k: from its first message on
        np.maximum(moved, on, out=moved)
    return np.maximum.accumulate(np.minimum(np.minimum(complete, w), moved))


def _fill_group(p: _Pushes, release: np.ndarray, grid: _Grid, out: dict,
                counts: dict) -> None:
    """Write one group's samples, validity, codes, held inputs and counts into ``out``."""
    name = GROUP_NAMES[p.group]
    ins = list(GROUP_INPUTS[p.group])
    n_in = len(ins)
    dup = ~p.first
    late = dup & (p.rank > release[p.slot - grid.k0])
    counts[name]['late'] = int(late.sum())
    counts[name]['duplicate'] = int((dup & ~late).sum())
    slots = p.slot[p.first] - grid.k0
    vals = p.values[p.first]
    fin = np.all(np.isfinite(vals[:, :n_in]), axis=1)
    counts[name]['missing'] = int(grid.n - len(slots))
    counts[name]['non_finite'] = int((~fin).sum())
    out['code'][slots[~fin], p.group] = COMM_NONFINITE
    out['code'][slots[fin], p.group] = COMM_OK
    out['valid'][slots[fin], p.group] = 1
    rows = np.full(grid.n, -1, np.int64)
    rows[slots[fin]] = np.flatnonzero(fin)
    fill = np.maximum.accumulate(rows)
    held = np.vstack([np.zeros((1, n_in)), vals[:, :n_in]])   # row 0: before any valid
    out['u'][:, ins] = held[fill + 1]
    if p.group == G_SW and vals.shape[1] > n_in and fin.any():
        out['trace'] = np.full((grid.n, vals.shape[1] - n_in), np.nan)
        out['trace'][slots[fin]] = vals[fin, n_in:]


def align_sorted(period_ns: int, window: int, expected: Iterable[int],
                 events: Iterable[tuple[int, np.ndarray, np.ndarray, np.ndarray]]) -> dict:
    """What :class:`joint_fdi.core.alignment.Aligner` releases for messages pushed in stamp order.

    ``events``: per group ``(group, stamp_ns (m,), order (m,), values (m, n_values))`` where
    ``order`` is the (strictly increasing within equal stamps, globally unique) push position
    among messages of equal stamp -- the push order is sorted by ``(stamp, order)``.  Groups
    not in ``expected`` are ignored, as :class:`joint_fdi.io.sources._Collector` drops them.

    On that input every slot from the first to the last is emitted; per group and slot the
    first message is the one used; nothing is out of order or delayed.  A later message of a
    slot is a ``duplicate`` if it arrives before the slot is released, else ``late``: slot k is
    releasable once all expected groups delivered for it (completion), every group missing in
    it delivered slot ``k + 2`` or later (moved on), or a message of slot ``k + window`` or newer
    arrived, and slots are released in order, so its release happens at the running maximum of
    the earliest of those positions over the slots up to k.  A slot without the
    group's message is ``missing``; a first message with a non-finite input is ``non_finite``;
    ``u`` forward-fills the last valid values (zeros before); the trace comes with the valid
    switching message.

    Returns ``k``, ``t``, ``u``, ``valid``, ``code``, ``trace`` (None if no message had one)
    and ``counts`` (the Aligner's ``summary()``).
    """
    expected = sorted(set(int(g) for g in expected))
    evs = [(int(g), np.asarray(s, np.int64), np.asarray(o, np.int64),
            np.asarray(v, np.float64)) for g, s, o, v in events]
    evs = [e for e in evs if e[0] in expected]
    counts = {GROUP_NAMES[g]: {e: 0 for e in COMM_EVENTS} for g in expected}
    if not any(len(s) for _g, s, _o, _v in evs):
        return _empty(counts)
    pushes, k_sorted, grid = _push_order(period_ns, evs)
    have = {p.group for p in pushes}
    release = _release(pushes, k_sorted, grid, window, have >= set(expected))
    out = {'u': np.zeros((grid.n, N_IN)), 'valid': np.zeros((grid.n, N_GROUPS), np.uint8),
           'code': np.full((grid.n, N_GROUPS), COMM_MISSING, np.int8), 'trace': None}
    for p in pushes:
        _fill_group(p, release, grid, out, counts)
    for g in expected:
        if g not in have:
            counts[GROUP_NAMES[g]]['missing'] = grid.n
    k = grid.slots().astype(np.int64)
    return {'k': k, 't': (k * period_ns) * 1e-9, 'counts': counts, **out}
