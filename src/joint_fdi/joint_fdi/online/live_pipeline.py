"""The live FDI pipeline: messages in arrival order -> residuals, flags, verdict, diagnostics.

:class:`LiveFdi` is what the FDI node runs, without any ROS machinery (it never imports rclpy and
never reads a clock: the node hands it the receive and publish wall times): each message goes
through :func:`joint_fdi.online.topic_decoding.decode` into the
:class:`joint_fdi.core.alignment.Aligner`, and every sample the aligner releases through
:meth:`joint_fdi.core.detector.FdiCore.step`.  The offline replay feeds the same decode ->
Aligner -> core chain in bag order, so on the same message sequence both give bit-identical
residuals.

Samples can be evaluated one by one (:meth:`LiveFdi.push`: decode, align, evaluate) or in
batches: :meth:`LiveFdi.accept` decodes and aligns a message and queues the samples it
released, :meth:`LiveFdi.evaluate` evaluates everything queued in one call of the compiled loop
(:meth:`FdiCore.run`, whose state carries on from call to call) and builds the outputs with
array operations.  Both give the same outputs, bit for bit; a node that has fallen behind (a
lock-step graph faster than real time, a stall) catches up at the batch cost, about a quarter
of the cost per sample.

Per released sample it produces a :class:`LiveOutput`: the residual vector (NaN where not
evaluated), the flags, one flag per method (any residual of the method flagged) plus a
``communication`` flag (an expected signal group was missing or non-finite in the sample), the
verdict, and whether the diagnostics are due (every ``DIAG_PERIOD_S`` of plant time and on every
level change).  :meth:`LiveFdi.diagnostics` builds the status lists of the diagnostic groups
(``limits``, ``estimation``, ``observers``, ``parity``, ``communication``):

- a residual is ERROR while flagged, WARN when it was flagged within the last ``RECENT_S`` or is
  not evaluated now (warm-up, a signal missing or recovering, or not available at all), else OK;
  a method's level is the worst of its residuals;
- a communication group is ERROR when it was missing or non-finite in the newest sample, WARN
  when that happened within ``RECENT_S`` or it had late, delayed, duplicate, out-of-order or
  malformed messages since the previous diagnostics (within ``RECENT_S``), else OK.
"""
from __future__ import annotations

from array import array
from dataclasses import dataclass
import math

import numpy as np
from numpy.typing import NDArray

from joint_fdi.core.alignment import Aligner, AlignError, Sample
from joint_fdi.core.detector import FdiCore
from joint_fdi.core.isolation import members
from joint_fdi.core.params import FdiParams
from joint_fdi.core.recording import COMM_EVENTS, COMM_MISSING, COMM_NONFINITE
from joint_fdi.core.signals import GROUP_NAMES, METHODS, N_RES, RESIDUALS, labelled_name
from joint_fdi.core.thresholds import Thresholds
from joint_fdi.online.topic_decoding import FDI_INPUT_TOPICS, TOPIC_GROUPS, decode
from joint_msgs_py.codec import Decoders
from joint_msgs_py.interface import InterfaceError
from joint_msgs_py.names import FDI_COMM_GROUP, FDI_DIAGNOSTIC_GROUPS

#: diagnostic levels (diagnostic_msgs/DiagnosticStatus)
OK, WARN, ERROR = 0, 1, 2
LEVEL_NAMES = ('OK', 'WARN', 'ERROR')
#: the method flags published per sample, in this order
FLAG_NAMES = METHODS + (FDI_COMM_GROUP,)
#: the diagnostic groups: one per method, then the communication
DIAGNOSTIC_GROUPS = FDI_DIAGNOSTIC_GROUPS
#: a flag (or communication event) this recent keeps its status at WARN [s]
RECENT_S = 1.0
#: period of the diagnostics in plant time [s]
DIAG_PERIOD_S = 0.1
_DIAG_PERIOD_NS = int(round(DIAG_PERIOD_S * 1e9))


class LiveError(ValueError):
    """The live FDI cannot be set up as asked (unknown input topic, no topic)."""


class MalformedMessage(ValueError):
    """A message does not have the graph's layout; it was counted and skipped."""


@dataclass
class LiveOutput:
    """What the FDI produced for one released sample."""

    k: int                                  # sample index (stamp / period)
    stamp_ns: int                           # plant time of the sample [ns]
    t: float                                # plant time of the sample [s]
    residuals: NDArray[np.float64]          # (N_RES,), NaN where not evaluated
    flags: NDArray[np.bool_]                # (N_RES,)
    method_flags: NDArray[np.float64]       # one per FLAG_NAMES, 1.0 / 0.0
    verdict: str                            # suspected component ('' = none)
    verdict_changed: bool                   # differs from the previous sample's (or first)
    levels: tuple                           # level per DIAGNOSTIC_GROUPS
    levels_changed: bool
    diag_due: bool                          # publish the diagnostics with this sample
    code: NDArray[np.int8]                  # communication code per group (COMM_*)
    recv_wall_s: float | None = None        # wall time of the message that released it [s]
    thresholds: NDArray[np.float64] | None = None   # the thresholds applied to this sample
    #: with ``diag_due``: per residual the plant time of its newest flag up to this sample,
    #: and per group of its newest missing / non-finite sample [s] (the diagnostics' input)
    last_flag_s: NDArray[np.float64] | None = None
    last_bad_s: NDArray[np.float64] | None = None


def _percentile_ms(x: NDArray[np.float64], q: float) -> float:
    return float(np.percentile(x, q) * 1e3) if x.size else math.nan


def _fmt(x: float) -> str:
    return f'{x:.6g}' if math.isfinite(x) else ('nan' if math.isnan(x) else str(x))


def residual_status(method: str, res, r: float, flagged: bool, threshold: float,
                    since_flag_s: float, missing: dict) -> tuple:
    """The diagnostic status of one residual (the node's and the replay's level rules).

    ERROR while flagged; WARN if flagged within the last RECENT_S, not available on these
    signals, or not evaluated now; else OK.  Key/values: residual, threshold, margin, flagged.
    """
    if flagged:
        level, text = ERROR, 'flagged'
    elif since_flag_s <= RECENT_S:
        level, text = WARN, f'flagged within the last {RECENT_S:g} s'
    elif res.name in missing:
        level, text = WARN, f'not available: {missing[res.name]}'
    elif math.isnan(r):
        level, text = WARN, 'not evaluated (warm-up or a signal missing)'
    else:
        level, text = OK, 'ok'
    margin = math.nan if math.isnan(r) else (math.inf if r == 0.0 else threshold / abs(r))
    return (f'joint_fdi/{method}/{res.name}', level, text, {
        f'residual ({res.unit})': _fmt(r), f'threshold ({res.unit})': _fmt(threshold),
        'margin (-)': _fmt(margin), 'flagged (-)': 'true' if flagged else 'false'})


def isolation_status(verdict: str) -> tuple:
    """The isolation's status for ``/diagnostics``: the verdict as its ranked set.

    OK without a verdict; WARN with one (the supervisor decides what it calls for).  Values:
    ``suspects (-)`` (the members, most suspected first, comma-separated), ``set size (-)``,
    and ``verdict (-)`` (the verdict topic's string).
    """
    ms = members(verdict)
    if not ms:
        return ('joint_fdi/isolation', OK, 'no fault', {'suspects (-)': '', 'set size (-)': 0,
                                                        'verdict (-)': ''})
    text = ms[0] if len(ms) == 1 else f'one of {{{", ".join(ms)}}}: the signals cannot ' \
        'tell them apart'
    return ('joint_fdi/isolation', WARN, text, {'suspects (-)': ', '.join(ms),
                                                'set size (-)': len(ms), 'verdict (-)': verdict})


def summary_status(group: str, statuses: list) -> tuple:
    """The summary status of a diagnostic group: the worst level of its statuses."""
    level = max((s[1] for s in statuses), default=OK)
    n = [sum(1 for s in statuses if s[1] == lv) for lv in (OK, WARN, ERROR)]
    return (f'joint_fdi/{group}', level, f'{n[2]} error, {n[1]} warn, {n[0]} ok',
            {'error (-)': n[2], 'warn (-)': n[1], 'ok (-)': n[0]})


class LiveFdi:
    """Decode, align and evaluate graph messages one at a time.

    Parameters
    ----------
    params : FdiParams
        The FDI's model and processing parameters (sample period [s], alignment window [s]).
    thresholds : Thresholds
        One threshold per residual (units of the residual).
    topics : sequence of str, optional
        The input topics the FDI receives (default: every topic of
        :data:`joint_fdi.online.topic_decoding.FDI_INPUT_TOPICS`); they decide which residuals
        can run.
    """

    def __init__(self, params: FdiParams, thresholds: Thresholds, topics=None, *,
                 spectral=None, disabled=None) -> None:
        topics = tuple(FDI_INPUT_TOPICS) if topics is None else tuple(topics)
        unknown = [t for t in topics if t not in FDI_INPUT_TOPICS]
        if unknown:
            raise LiveError(f'{unknown[0]} is not an FDI input topic (known: '
                            f'{", ".join(FDI_INPUT_TOPICS)})')
        if not topics:
            raise LiveError('the FDI needs at least one input topic')
        self.topics = topics
        self.groups = tuple(g for t in topics for g in TOPIC_GROUPS[t])
        self.core = FdiCore(params, thresholds, self.groups, spectral=spectral,
                            disabled=disabled)
        proc = params.processing
        self.aligner = Aligner(proc.sample_period_s, proc.align_window_s, expected=self.groups)
        self.period_ns = self.aligner.period_ns
        self.thresholds = np.asarray(thresholds.values, dtype=np.float64)
        self.names = tuple(labelled_name(r) for r in RESIDUALS)
        self._expected = np.array(sorted(GROUP_NAMES.index(g) for g in self.groups))
        self._method_idx = [np.array([i for i, r in enumerate(RESIDUALS) if r.method == m])
                            for m in METHODS]
        #: (methods, residuals) membership, so that "any residual of each method" is one
        #: matrix product per sample instead of a numpy call per method
        self._members = np.zeros((len(METHODS), N_RES))
        for j, idx in enumerate(self._method_idx):
            self._members[j, idx] = 1.0
        self._last_flag = np.full(N_RES, -np.inf)
        self._last_bad = np.full(len(GROUP_NAMES), -np.inf)     # missing / non-finite, per group
        self._group_topic = {g: t for t in topics for g in TOPIC_GROUPS[t]}
        self.malformed = {t: 0 for t in topics}
        self._event_totals: dict[str, int] = {}
        self._last_event = {g: -np.inf for g in self.groups}
        self.last: LiveOutput | None = None
        self._verdict: str | None = None
        self._levels: tuple | None = None
        self._diag_slot: int | None = None
        self.samples = 0
        #: released samples waiting for :meth:`evaluate`, with their receive wall times
        self._pending: list[tuple[Sample, float | None]] = []
        self._latency = array('d')
        decoders = Decoders()
        self._cdr = {t: decoders.for_type(FDI_INPUT_TOPICS[t]) for t in topics}

    # ------------------------------------------------------------------ input
    def push(self, topic: str, msg, recv_wall_s: float | None = None) -> list[LiveOutput]:
        """One received message; returns the outputs of the samples it released.

        ``recv_wall_s`` is the wall time [s] the message was received (for the latency figures).
        Raises :class:`MalformedMessage` (after counting it) for a message without the graph's
        layout; the FDI state is unchanged then.  Samples queued by :meth:`accept` before are
        evaluated first.
        """
        self.accept(topic, msg, recv_wall_s)
        return self.evaluate()

    def push_cdr(self, topic: str, data: bytes, recv_wall_s: float | None = None
                 ) -> list[LiveOutput]:
        """As :meth:`push`, for the serialized message (a raw subscription's bytes)."""
        self.accept_cdr(topic, data, recv_wall_s)
        return self.evaluate()

    def accept(self, topic: str, msg, recv_wall_s: float | None = None) -> int:
        """Decode and align one message; queue the samples it released for :meth:`evaluate`.

        Returns how many samples are queued now.  Raises :class:`MalformedMessage` as
        :meth:`push` does.
        """
        if topic not in self.malformed:
            raise LiveError(f'{topic} is not one of this FDI\'s input topics')
        try:
            items = decode(topic, msg)
        except (InterfaceError, AttributeError, TypeError, ValueError, IndexError,
                OverflowError) as err:
            self.malformed[topic] += 1
            raise MalformedMessage(f'{topic}: {err}') from err
        try:
            for g, stamp, values in items:
                for sample in self.aligner.push(g, stamp, values):
                    self._pending.append((sample, recv_wall_s))
        except AlignError as err:               # not from a message the decoder accepted
            self.malformed[topic] += 1
            raise MalformedMessage(f'{topic}: {err}') from err
        return len(self._pending)

    def accept_cdr(self, topic: str, data: bytes, recv_wall_s: float | None = None) -> int:
        """As :meth:`accept`, for the serialized message (a raw subscription's bytes).

        Decoded with :mod:`joint_msgs_py.codec` into a view with the message's fields, so both
        paths see the same values; bytes that do not decode are a malformed message.
        """
        try:
            fn = self._cdr[topic]
        except KeyError:
            raise LiveError(f'{topic} is not one of this FDI\'s input topics') from None
        try:
            msg = fn(data)
        except InterfaceError as err:
            self.malformed[topic] += 1
            raise MalformedMessage(f'{topic}: {err}') from err
        return self.accept(topic, msg, recv_wall_s)

    @property
    def pending(self) -> int:
        """Samples released by the aligner and not yet evaluated."""
        return len(self._pending)

    def evaluate(self) -> list[LiveOutput]:
        """Evaluate every queued sample (one compiled loop for several); their outputs."""
        pending, self._pending = self._pending, []
        if len(pending) > 1 and self._batchable(pending):
            return self._batch(pending)
        return [self._step(s, recv) for s, recv in pending]

    def flush(self) -> list[LiveOutput]:
        """Evaluate every sample still queued or waiting in the aligner (end of the stream)."""
        self._pending.extend((s, None) for s in self.aligner.flush())
        return self.evaluate()

    def _step(self, s: Sample, recv_wall_s: float | None) -> LiveOutput:
        r, f, verdict = self.core.step(s.t, s.u, s.valid, trace=s.trace, code=s.code)
        t = s.t
        self._last_flag[f] = t
        ce = s.code[self._expected]
        bad_idx = self._expected[(ce == COMM_MISSING) | (ce == COMM_NONFINITE)]
        self._last_bad[bad_idx] = t
        mflags = np.empty(len(FLAG_NAMES))
        mflags[:-1] = self._members @ f > 0.0
        mflags[-1] = 1.0 if bad_idx.size else 0.0
        levels = self._sample_levels(t, r, f, bad_idx.size > 0)
        stamp_ns = s.k * self.period_ns
        slot = stamp_ns // _DIAG_PERIOD_NS
        levels_changed = levels != self._levels
        due = levels_changed or slot != self._diag_slot
        self._diag_slot = slot
        out = LiveOutput(k=s.k, stamp_ns=stamp_ns, t=t, residuals=r, flags=f,
                         method_flags=mflags, verdict=verdict,
                         verdict_changed=verdict != self._verdict, levels=levels,
                         levels_changed=levels_changed, diag_due=due, code=s.code,
                         recv_wall_s=recv_wall_s,
                         thresholds=self.core.last_thresholds)
        if due:
            out.last_flag_s = self._last_flag.copy()
            out.last_bad_s = self._last_bad.copy()
        self._verdict = verdict
        self._levels = levels
        self.last = out
        self.samples += 1
        return out

    def _batchable(self, pending: list) -> bool:
        """Whether the compiled loop sees these samples' duty traces as :meth:`_step` does.

        A step uses a trace of the right width even with a non-finite value in it; the loop
        takes such a row for no trace.  Such a batch (a corrupted drive message) goes sample
        by sample.
        """
        width = self.core.n_trace
        return all(s.trace is None or s.trace.shape != (width,) or np.isfinite(s.trace).all()
                   for s, _ in pending)

    def _batch(self, pending: list) -> list[LiveOutput]:
        """:meth:`_step` for several samples at once: one compiled loop, array bookkeeping."""
        samples = [s for s, _ in pending]
        n = len(samples)
        k = np.fromiter((s.k for s in samples), np.int64, n)
        t = np.fromiter((s.t for s in samples), np.float64, n)
        u = np.stack([s.u for s in samples])
        valid = np.stack([s.valid for s in samples])
        code = np.stack([s.code for s in samples])
        trace = None
        width = self.core.n_trace
        if width and any(s.trace is not None for s in samples):
            trace = np.full((n, width), np.nan)
            for i, s in enumerate(samples):
                if s.trace is not None and s.trace.shape == (width,):
                    trace[i] = s.trace
        core = self.core
        out = core.run(t, u, valid, trace, code)
        core.last_thresholds = out.applied[-1].copy()
        core.last_tolerance = out.tolerance[-1].copy()
        core.last_used_trace = bool(out.used_trace[-1])
        r, f = out.residuals, out.flags
        # the newest flag per residual and the newest bad sample per group, up to each sample
        last_flag = np.maximum(np.maximum.accumulate(np.where(f, t[:, None], -np.inf), axis=0),
                               self._last_flag)
        ce = code[:, self._expected]
        bad = (ce == COMM_MISSING) | (ce == COMM_NONFINITE)
        last_bad = np.empty((n, len(GROUP_NAMES)))
        last_bad[:] = self._last_bad
        last_bad[:, self._expected] = np.maximum(
            np.maximum.accumulate(np.where(bad, t[:, None], -np.inf), axis=0),
            self._last_bad[self._expected])
        m = self._members
        flagged = f @ m.T > 0.0
        warn = (((t[:, None] - last_flag) <= RECENT_S) | np.isnan(r)) @ m.T > 0.0
        comm_bad = bad.any(axis=1)
        comm_warn = ((t[:, None] - last_bad[:, self._expected]) <= RECENT_S).any(axis=1)
        levels = np.column_stack([np.where(flagged, ERROR, np.where(warn, WARN, OK)),
                                  np.where(comm_bad, ERROR, np.where(comm_warn, WARN, OK))])
        mflags = np.column_stack([flagged, comm_bad]).astype(np.float64)
        stamp_ns = k * self.period_ns
        slots = (stamp_ns // _DIAG_PERIOD_NS).tolist()
        outs = []
        for i, lv in enumerate(levels.tolist()):
            lv = tuple(lv)
            verdict = out.verdict[i]
            levels_changed = lv != self._levels
            due = levels_changed or slots[i] != self._diag_slot
            self._diag_slot = slots[i]
            o = LiveOutput(k=int(k[i]), stamp_ns=int(stamp_ns[i]), t=float(t[i]),
                           residuals=r[i], flags=f[i], method_flags=mflags[i], verdict=verdict,
                           verdict_changed=verdict != self._verdict, levels=lv,
                           levels_changed=levels_changed, diag_due=due, code=samples[i].code,
                           recv_wall_s=pending[i][1], thresholds=out.applied[i])
            if due:
                o.last_flag_s = last_flag[i].copy()
                o.last_bad_s = last_bad[i].copy()
            self._verdict = verdict
            self._levels = lv
            outs.append(o)
        self._last_flag = last_flag[-1].copy()
        self._last_bad = last_bad[-1].copy()
        self.last = outs[-1]
        self.samples += n
        return outs

    def _sample_levels(self, t: float, r, f, comm_bad: bool) -> tuple:
        m = self._members
        flagged = m @ f > 0.0
        warn = m @ (((t - self._last_flag) <= RECENT_S) | np.isnan(r)) > 0.0
        out = np.where(flagged, ERROR, np.where(warn, WARN, OK)).tolist()
        if comm_bad:
            out.append(ERROR)
        elif ((t - self._last_bad[self._expected]) <= RECENT_S).any():
            out.append(WARN)
        else:
            out.append(OK)
        return tuple(out)

    # ------------------------------------------------------------------ output
    def mark_published(self, outputs: list[LiveOutput], wall_s: float) -> None:
        """The node published ``outputs`` at wall time ``wall_s`` [s]: record their latency."""
        for o in outputs:
            if o.recv_wall_s is not None:
                self._latency.append(wall_s - o.recv_wall_s)

    def latency(self) -> dict:
        """Added latency (receive of the completing message -> publish): n, p50/p99/max [ms]."""
        x = np.frombuffer(self._latency, dtype=np.float64) if len(self._latency) else \
            np.empty(0)
        return {'n': int(x.size), 'p50_ms': _percentile_ms(x, 50.0),
                'p99_ms': _percentile_ms(x, 99.0),
                'max_ms': float(x.max() * 1e3) if x.size else math.nan}

    def comm_counts(self) -> dict:
        """Per expected group: counts of COMM_EVENTS and of malformed messages of its topic."""
        out = self.aligner.summary()
        for g, counts in out.items():
            counts['malformed'] = self.malformed[self._group_topic[g]]
        return out

    def diagnostics(self, t: float | None = None, output: LiveOutput | None = None) -> dict:
        """Status lists per diagnostic group at plant time ``t`` [s] (default: newest sample).

        ``output``: the sample the statuses are for (one with ``diag_due``; default the newest),
        so that a batch's diagnostics say what they said sample by sample.  The communication
        counts are those at the call.  Returns ``{group: [(name, level, message,
        {key (unit): value}), ...]}``; the first status of each group is its summary (the worst
        level of the others).
        """
        last = self.last if output is None else output
        last_flag, last_bad = self._last_flag, self._last_bad
        if output is not None and output.last_flag_s is not None:
            last_flag, last_bad = output.last_flag_s, output.last_bad_s
        if t is None:
            t = last.t if last is not None else 0.0
        r = last.residuals if last is not None else np.full(N_RES, np.nan)
        f = last.flags if last is not None else np.zeros(N_RES, dtype=bool)
        missing = self.core.availability.missing
        out = {}
        for method, idx in zip(METHODS, self._method_idx):
            statuses = []
            for i in idx:
                thr = float(last.thresholds[i] if last is not None else self.thresholds[i])
                statuses.append(residual_status(method, RESIDUALS[i], float(r[i]), bool(f[i]),
                                                thr, t - last_flag[i], missing))
            out[method] = [summary_status(method, statuses)] + statuses
        statuses = []
        counts = self.comm_counts()
        code = last.code if last is not None else None
        for g, c in counts.items():
            gi = GROUP_NAMES.index(g)
            total = sum(v for e, v in c.items() if e not in ('missing', 'non_finite'))
            if total != self._event_totals.get(g, 0):
                self._last_event[g] = t
            self._event_totals[g] = total
            if code is not None and code[gi] in (COMM_MISSING, COMM_NONFINITE):
                level, text = ERROR, 'missing or non-finite now'
            elif t - last_bad[gi] <= RECENT_S:
                level, text = WARN, f'missing or non-finite within the last {RECENT_S:g} s'
            elif t - self._last_event[g] <= RECENT_S:
                level, text = WARN, 'late, delayed, duplicate, out-of-order or malformed ' \
                    'messages'
            else:
                level, text = OK, 'ok'
            statuses.append((f'joint_fdi/communication/{g}', level, text, {
                f'{e} (-)': c[e] for e in COMM_EVENTS + ('malformed',)}))
        out[FDI_COMM_GROUP] = [summary_status(FDI_COMM_GROUP, statuses)] + statuses
        return out
