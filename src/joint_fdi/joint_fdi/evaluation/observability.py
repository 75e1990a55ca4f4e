"""Does a fault change what the FDI can measure?  Faulty run against its fault-free twin.

The campaign (:mod:`joint_fdi.evaluation.campaign.worker`) simulates, beside every fault scenario,
the same run without the fault -- same seed (so the same sensor and drive noise, sample for
sample), the same trajectory, load and duration.  Before the onset the two are bit-identical; after
it, their difference is exactly what the fault did to the signals the FDI reads.  :func:`deviations`
divides, per measured signal, the largest ``|faulty - twin|`` after the onset by that signal's
noise / resolution level (:func:`signal_levels`, from the *simulated* sensors' parameters) and
calls the fault **observable** when some signal moved by more than :data:`OBSERVABLE_FACTOR`
levels, or when the fault changed what the communication checks see (messages missing, late,
duplicated, ...).  A fault that is not observable in this sense cannot be detected by any method
from these signals; one that is observable but not detected is a limit of the FDI.

The levels (the evaluation reads the plant's sensor parameters, never the FDI):

- ``q``, ``theta_m``: one encoder count, ``2 pi / counts_per_rev`` (the reading is quantized,
  noise-free);
- ``tau_j``, ``i1..i3``, ``u_dc``: ``max(noise_std, lsb)`` of the analog chain (torque sensor,
  line-current sensors, bus-voltage ADC);
- ``i_q`` (the drive's current): the line-current sensors' level -- the drive computes it from
  the same ADCs; its per-period mean is less noisy, so this level is conservative.

How close each residual came to its threshold, after and before the onset, is
:func:`peak_ratios` (against the thresholds the core applied, :func:`applied_thresholds`, and
against the fixed ones alone, :func:`fixed_thresholds`).

The duties and the torque command are not measurements (they follow from the encoder through
the controller and the drive); their deviations are recorded, without a level.  This module has
no simulation in it: the campaign passes the arrays and the sensor parameters.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from joint_fdi.core.signals import GROUP_NAMES, INPUT_GROUP, INPUT_NAMES, RESIDUAL_NAMES
from joint_fdi.evaluation.detection_tables import NONE, classify

#: a fault is observable when a measured signal moves by more than this many noise levels: a
#: Gaussian deviation of 5 sigma has a probability of 6e-7 per sample (a held noisy reading,
#: whose difference to the twin is noise, stays below it), an encoder 5 counts
OBSERVABLE_FACTOR = 5.0
#: the FDI inputs that are measurements (the others: duties and command)
MEASURED = ('q', 'theta_m', 'tau_j', 'i1', 'i2', 'i3', 'i_q', 'u_dc')


def signal_levels(sensors: Any) -> dict[str, float]:
    """Noise / resolution level of each measured FDI input (signal unit).

    ``sensors``: the plant's sensor parameters (:class:`joint_sim.sensors.SensorBankParams`:
    ``link_encoder``/``motor_encoder`` with ``counts_per_rev``, ``torque.analog``, ``current``
    and ``bus_voltage`` with ``noise_std``, ``range_min``, ``range_max`` and ``bits``).
    """
    def analog(a: Any) -> float:
        lsb = (float(a.range_max) - float(a.range_min)) / float(2 ** int(a.bits))
        return max(float(a.noise_std), lsb)

    cur = analog(sensors.current)
    return {'q': 2.0 * math.pi / int(sensors.link_encoder.counts_per_rev),
            'theta_m': 2.0 * math.pi / int(sensors.motor_encoder.counts_per_rev),
            'tau_j': analog(sensors.torque.analog), 'i1': cur, 'i2': cur, 'i3': cur,
            'i_q': cur, 'u_dc': analog(sensors.bus_voltage)}


def _sig(x: float) -> float:
    """4 significant digits (summaries carry no float noise)."""
    if not math.isfinite(x) or x == 0.0:
        return float(x)
    return float(f'{x:.4g}')


def deviations(t: NDArray[np.float64], onset_s: float, groups: Sequence[str],
               u: NDArray[np.float64], valid: NDArray[np.uint8], comm_code: NDArray[np.int8],
               twin_u: NDArray[np.float64], twin_valid: NDArray[np.uint8],
               twin_comm_code: NDArray[np.int8], levels: Mapping[str, float],
               factor: float = OBSERVABLE_FACTOR) -> dict:
    """How far the faulty run's FDI inputs moved from the fault-free twin's after the onset.

    Parameters
    ----------
    t
        Sample times in s, shape (n,), the same for both runs.
    onset_s
        Fault onset in s; only ``t >= onset_s`` counts.
    groups
        The signal groups of the recording (the variant's inputs); other inputs are skipped.
    u, valid, comm_code
        The faulty run's FDI inputs (n, N_IN), validity and communication codes (n, N_GROUPS).
    twin_u, twin_valid, twin_comm_code
        The same of the fault-free twin.
    levels
        Noise / resolution level per measured input (:func:`signal_levels`), signal unit.
    factor
        Observable when ``max |faulty - twin| > factor * level`` for some measured input.

    Returns
    -------
    dict
        ``signals``: per input ``max_dev`` (signal unit), ``level`` and ``ratio`` (None for the
        duties and the command), ``first_s`` (first time beyond ``factor`` levels, None if
        never); ``comm``: per group the share of samples after the onset whose validity or
        communication code differs from the twin's; ``strongest`` (the measured input with
        the largest ratio), ``max_ratio``, ``observable``, ``first_change_s`` (the first
        sample where a measured input moved beyond ``factor`` levels or the communication
        state changed), ``factor``; ``change``, the samples where something changed marked
        by the rule of the detection tables
        (:func:`joint_fdi.evaluation.detection_tables.classify`: ``✓`` a lasting change,
        against which a steady flag is asked for, ``✓*`` a transient one, e.g. a
        single-sample peak, ``-`` none) and ``changed_s``, their total time in s.
    """
    t = np.asarray(t, np.float64)
    if u.shape != twin_u.shape or valid.shape != twin_valid.shape or t.shape[0] != u.shape[0]:
        raise ValueError(f'faulty and twin runs differ in shape: {u.shape} vs {twin_u.shape}, '
                         f'{valid.shape} vs {twin_valid.shape}, t {t.shape}')
    after = t >= onset_s - 1e-12
    changed = np.zeros(t.size, dtype=bool)
    have = set(groups)
    signals: dict[str, dict] = {}
    first_change = math.inf
    best, best_ratio = None, 0.0
    for i, name in enumerate(INPUT_NAMES):
        g = INPUT_GROUP[i]
        if GROUP_NAMES[g] not in have:
            continue
        both = after & (valid[:, g] != 0) & (twin_valid[:, g] != 0)
        d = np.abs(np.asarray(u[:, i], np.float64) - np.asarray(twin_u[:, i], np.float64))
        d = np.where(both & np.isfinite(d), d, 0.0)   # non-finite readings are invalid
        max_dev = float(d.max()) if both.any() else 0.0
        level = levels.get(name) if name in MEASURED else None
        entry = {'max_dev': _sig(max_dev), 'level': None if level is None else _sig(level),
                 'ratio': None, 'first_s': None}
        if level is not None and level > 0.0:
            ratio = max_dev / level
            entry['ratio'] = _sig(ratio)
            beyond = d > factor * level
            changed |= beyond
            if beyond.any():
                k = int(np.argmax(beyond))
                entry['first_s'] = round(float(t[k]), 6)
                first_change = min(first_change, float(t[k]))
            if ratio > best_ratio:
                best, best_ratio = name, ratio
        signals[name] = entry
    comm: dict[str, float] = {}
    for name in groups:
        g = GROUP_NAMES.index(name)
        diff = after & ((valid[:, g] != twin_valid[:, g])
                        | (comm_code[:, g] != twin_comm_code[:, g]))
        changed |= diff
        if diff.any():
            comm[name] = _sig(float(diff.sum()) / max(int(after.sum()), 1))
            first_change = min(first_change, float(t[int(np.argmax(diff))]))
    observable = best_ratio > factor or bool(comm)
    dt = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    lasting = classify(changed, t, onset_s) if t.size > 1 else NONE
    return {'signals': signals, 'comm': comm, 'strongest': best, 'max_ratio': _sig(best_ratio),
            'observable': observable, 'factor': factor, 'change': lasting,
            'changed_s': round(float(changed.sum()) * dt, 6),
            'first_change_s': None if not math.isfinite(first_change)
            else round(first_change, 6)}


# ----------------------------------------------------------------------------- residual peaks
def applied_thresholds(thresholds, out, n: int) -> np.ndarray:
    """The threshold of every residual at every sample (n, N_RES), as the core applied it.

    Uses the core's own per-sample thresholds when its output has them (``out.applied``);
    else ``thresholds.applied`` with the line-current observer's trace use (and the operating
    point, ``out.op``, of dynamic thresholds, where the output carries it); else the fixed
    values.
    """
    for attr in ('applied', 'thresholds'):
        per = getattr(out, attr, None)
        if per is not None and np.shape(per) == (n, len(RESIDUAL_NAMES)):
            return np.asarray(per, np.float64)
    used = out.used_trace if out.used_trace is not None else np.ones(n, dtype=bool)
    used = np.asarray(used, dtype=bool)
    if hasattr(thresholds, 'applied'):
        op = getattr(out, 'op', None)
        thr = thresholds.applied(used, op) if op is not None else thresholds.applied(used)
        return np.broadcast_to(np.asarray(thr, np.float64), (n, len(RESIDUAL_NAMES)))
    return fixed_thresholds(thresholds, out, n)


def peak_ratios(t: np.ndarray, residuals: np.ndarray, thresholds: np.ndarray,
                onset_s: float | None, enabled: Sequence[str],
                fixed: np.ndarray | None = None) -> dict[str, list]:
    """Per enabled residual the largest |r|/threshold after and before the onset.

    Each entry is ``[max |r|/threshold after the onset, the same before it, max |r|/fixed
    threshold after the onset]``.
    ``thresholds`` (n, N_RES): the thresholds the core applied (dynamic ones included);
    ``fixed`` (n, N_RES) or (N_RES,): the fixed thresholds alone (the thesis's rule), None to
    leave the third figure out.  ``residuals`` are taken as float32 (as the record stores
    them), so the figures can be recomputed from a record; NaN (not evaluated) is skipped, a
    residual never evaluated in a window gives None; 4 significant digits.  A fault-free run
    (``onset_s`` None) has only a "before".
    """
    r = np.abs(np.asarray(residuals, np.float32).astype(np.float64))
    with np.errstate(invalid='ignore', divide='ignore'):
        ratio = r / np.asarray(thresholds, np.float64)
        ratio_fixed = None if fixed is None else r / np.asarray(fixed, np.float64)
    after = (t >= onset_s - 1e-12) if onset_s is not None else np.zeros(t.size, dtype=bool)
    out: dict[str, list] = {}

    def peak(col: np.ndarray) -> float | None:
        col = col[np.isfinite(col)]
        return float(f'{float(col.max()):.4g}') if col.size else None

    for name in enabled:
        i = RESIDUAL_NAMES.index(name)
        out[name] = [peak(ratio[after, i]), peak(ratio[~after, i])]
        if ratio_fixed is not None:
            out[name].append(peak(ratio_fixed[after, i]))
    return out


def fixed_thresholds(thresholds, out, n: int) -> np.ndarray:
    """The fixed thresholds of every sample (n, N_RES).

    The calibrated values, with the line-current observer's no-trace values where it ran
    without the duty trace, plus the model-tolerance terms the core added (``out.tolerance``:
    the same for either rule).
    """
    used = out.used_trace if out.used_trace is not None else np.ones(n, dtype=bool)
    fixed = np.where(np.asarray(used, dtype=bool)[:, None], thresholds.values,
                     thresholds.values_no_trace)
    tol = getattr(out, 'tolerance', None)
    return fixed + tol if tol is not None and np.shape(tol) == fixed.shape else fixed
