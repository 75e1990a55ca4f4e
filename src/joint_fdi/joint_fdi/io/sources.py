"""Recordings of any kind as FDI input: graph bags, foreign bags through a mapping, CSV logs.

Three kinds of source become one :class:`joint_fdi.core.recording.Recording`, always through
the same path as the live FDI node: messages in bag order -> ``(group, stamp_ns, values)`` ->
:class:`joint_fdi.core.alignment.Aligner` -> aligned samples.  Bags are read by
:class:`joint_msgs_py.bag.BagReader` (every MCAP chunk CRC-checked).

- **Graph bags** (a rosbag2 folder, ``.mcap`` or ``.db3``, with the joint graph's topics):
  :func:`joint_fdi.online.topic_decoding.decode` on the messages as rosbags decodes them (same
  field values as the rclpy messages the node receives; with the drive's per-PWM duty trace,
  ``Recording.trace``, when the drive-state messages carry it); the groups are the union of
  :data:`joint_fdi.online.topic_decoding.TOPIC_GROUPS` over the input topics the bag has.
- **Foreign bags** (a prototype's ``/joint_states`` etc.) through a topic-mapping YAML (see
  ``config/mapping_prototype_joint_states.yaml``): per FDI input a topic, a field path
  (``position[1]``, ``vector.x``, ``data``, ``position[name=motor]``), ``scale``/``offset`` to
  SI and the stamp source (``header`` or ``log_time``).  **All inputs of one signal group must
  come from one topic** (and one stamp source): a group is one message stream, as in the graph,
  so a group is valid exactly when its message is (checked when the mapping is loaded).
- **CSV logs** (``.csv``) through a column mapping (``config/mapping_csv_example.yaml``): a
  ``time_column`` (times ``time_scale`` or ``time_unit`` gives s) or a ``sample_rate_hz``, per
  input a ``column`` (or a list of columns, their mean) with ``unit`` and/or ``scale``/``offset``
  (:mod:`joint_fdi.io.csv_log`).  Each row is one message per group; a NaN or empty cell makes
  that group's sample invalid.  Logged velocities (``dq``, ``dtheta_m``) are kept in
  ``Recording.extra['velocity']`` (n, 2), NaN where not logged, with the mapping's
  ``velocity_use`` in ``Recording.extra['velocity_use']``.

**Rate and clock.**  CSV logs and foreign bags are put on *their own* sample grid: the period is
estimated from all sample times (:func:`joint_fdi.io.timing.fit_grid`: a logger clock a fraction
of a percent off, stamp jitter and late stamps are the logger's, not message faults), every
sample is re-stamped onto the fitted grid, and real gaps (slots without a sample) remain
(``missing`` in the communication counts, listed in ``SourceData.timing``).  The caller then
derives the FDI's processing for ``SourceData.timing.period_s`` with
:func:`joint_fdi.core.rate.for_period`.  With ``period_s`` given, the recording is put on that
period instead (refused when the fitted one differs by more than 1 %).  Graph bags are on the
FDI's grid by construction and are read as they are.

**Mappings** may hold a ``{joint}`` placeholder in column names, fields or topics (multi-joint
logs, one joint at a time: ``joint=K``), and ``motor_angle_side: link`` (theta_m and dtheta_m
are multiplied by the gear ratio of the FDI parameters, so the FDI sees the motor side; with a
commissioned link-side model of gear ratio 1 that is the identity).

Foreign bags and CSV logs carry the period-mean duties only (no per-PWM trace): the line-current
observer then uses the mean duties, as the core does for any sample without a trace.

A graph bag that is a complete, indexed MCAP file is read by the vectorized path of
:mod:`joint_fdi.io.fast_bag` (the same recording, bit for bit, ~15x faster); any other bag, and
any bag that path has a doubt about, goes message by message as described above.

Bad input raises :class:`SourceError` (the bag reader's :class:`joint_msgs_py.bag.BagError`
turned into one) naming the file and the problem.  A bag that breaks off (truncated or corrupt
MCAP) still yields every message before the break, then raises :class:`SourceError` with
``partial`` set: :func:`load_recording` attaches the recording of what
was read so far (``err.recording``).
"""
from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
import math
from pathlib import Path
from typing import Any

import numpy as np

from joint_fdi.core.alignment import Aligner, AlignError, stack_samples
from joint_fdi.core.params import FdiParams, load_fdi_params
from joint_fdi.core.recording import COMM_MISSING, COMM_OK, Recording
from joint_fdi.core.signals import GROUP_INPUTS, GROUP_NAMES, INPUT_NAMES
from joint_fdi.io.csv_log import read_csv_columns
from joint_fdi.io.errors import SourceError
from joint_fdi.io.fast_align import align_sorted, end_slot, slot_of
from joint_fdi.io.mapping import (
    VELOCITY_NAMES, ForeignDecoder, InputMap, SourceMapping, load_mapping,
)
from joint_fdi.io.timing import (
    GridFit, Timing, TimingError, fit_grid, graph_timing, regrid_streams,
)
from joint_fdi.online import topic_decoding as fdi_topics
from joint_msgs_py import interface as itf
from joint_msgs_py.bag import BagError, BagMessage, BagReader

#: rate mismatch (relative) between a CSV log and the FDI sample period that is refused
RATE_TOLERANCE = 0.01
_MALFORMED = (itf.InterfaceError, AttributeError, TypeError, ValueError, IndexError,
              OverflowError)

__all__ = ['ForeignDecoder', 'InputMap', 'SourceData', 'SourceError', 'SourceMapping', 'Timing',
           'VELOCITY_NAMES', 'comm_invalid', 'load_mapping', 'load_messages', 'load_recording',
           'read_source']


# ============================================================================== bags
def _open_bag(path: Path) -> BagReader:
    """The reader of a bag path; :class:`SourceError` if it is none."""
    if not path.exists():
        raise SourceError(f'{path}: no such recording')
    if path.is_file() and path.suffix not in ('.mcap', '.db3'):
        raise SourceError(f'{path}: unknown recording kind (want a bag folder, .mcap, .db3 or '
                          '.csv)')
    try:
        return BagReader(path)
    except BagError as err:
        raise SourceError.from_bag_error(err) from err


def _bag_messages(reader: BagReader, topics: Iterable[str] | None) -> Iterator[BagMessage]:
    """``reader.messages(topics)``, a :class:`BagError` raised as :class:`SourceError`."""
    try:
        yield from reader.messages(topics)
    except BagError as err:
        raise SourceError.from_bag_error(err) from err


def load_messages(path: str | Path, mapping: SourceMapping | str | Path | None = None
                  ) -> Iterator[tuple[str, int, Any]]:
    """Yield ``(topic, log_time_ns, msg)`` of a rosbag2 bag (MCAP or sqlite3) in bag order.

    Parameters
    ----------
    path
        Bag folder, its ``.mcap``/``.db3`` file, or a bare ``.mcap`` file.
    mapping
        Optional topic mapping (:class:`SourceMapping` or its YAML file): only its topics are
        read, and a topic the bag lacks raises :class:`SourceError` listing the bag's topics.

    Raises
    ------
    SourceError
        Missing path, unreadable bag; a bag that breaks off raises after yielding every message
        before the break, with ``partial=True``.
    """
    reader = _open_bag(Path(path))
    topics = None
    if mapping is not None:
        topics = sorted(load_mapping(mapping).topics)
    for m in _bag_messages(reader, topics):
        yield m.topic, m.log_time_ns, m.msg


@dataclass
class SourceData:
    """What a source gave: the recording, its kind, the raw bag messages kept, the break."""

    recording: Recording
    kind: str                      # 'graph', 'foreign' or 'csv'
    #: the FDI input messages of a graph bag in bag order (BagMessage, or fast_bag.RawMessage
    #: with the same fields; ``msg`` decoded on access), when asked for with ``keep_raw``
    raw: list = field(default_factory=list)
    error: SourceError | None = None
    #: the sample timing: the grid the recording is on, jitter, clock ratio, gaps
    timing: Timing | None = None


class _Collector:
    """Aligner + the released samples stacked into arrays."""

    def __init__(self, params: FdiParams, groups: Iterable[str],
                 period_s: float | None = None) -> None:
        self.groups = tuple(g for g in GROUP_NAMES if g in set(groups))
        self.aligner = Aligner(period_s=period_s or params.processing.sample_period_s,
                               window_s=params.processing.align_window_s, expected=self.groups)
        self.samples: list = []

    def push(self, group: int, stamp_ns: int, values) -> None:
        if GROUP_NAMES[group] in self.groups:
            self.samples.extend(self.aligner.push(group, stamp_ns, values))

    def recording(self, source: str) -> Recording:
        self.samples.extend(self.aligner.flush())
        a = stack_samples(self.samples)
        return Recording(t=a['t'], u=a['u'], valid=a['valid'], groups=self.groups,
                         source=source, comm=self.aligner.summary(), comm_code=a['code'],
                         extra={'stamp_ns': a['k'] * self.aligner.period_ns},
                         trace=a['trace'])


def _restrict(groups: Iterable[str], inputs: Iterable[str] | None) -> tuple:
    groups = tuple(groups)
    if inputs is None:
        return groups
    inputs = [s.strip() for s in inputs if s.strip()]
    unknown = sorted(set(inputs) - set(INPUT_NAMES))
    if unknown:
        raise SourceError(f'--inputs: unknown input {unknown[0]!r} '
                          f'(known: {", ".join(INPUT_NAMES)})')
    keep = []
    for g, ins in GROUP_INPUTS.items():
        names = [INPUT_NAMES[i] for i in ins]
        chosen = [n for n in names if n in inputs]
        if chosen and len(chosen) != len(names):
            raise SourceError(f'--inputs: group {GROUP_NAMES[g]} needs all of {names}, got '
                              f'{chosen}')
        if chosen:
            if GROUP_NAMES[g] not in groups:
                raise SourceError(f'--inputs: the recording has no {", ".join(names)} '
                                  f'(its signal groups: {", ".join(groups) or "none"})')
            keep.append(GROUP_NAMES[g])
    return tuple(keep)


@dataclass
class _BagPlan:
    """What to read from a bag and how: its kind, topics, groups and message decoder."""

    kind: str                                        # 'graph' or 'foreign'
    topics: list[str]
    groups: tuple
    decode: Any                                      # BagMessage -> [(group, stamp, values)]
    malformed: dict[str, int] = field(default_factory=dict)   # group -> messages skipped


def _graph_plan(reader: BagReader, path: Path, inputs: Iterable[str] | None) -> _BagPlan:
    in_topics = [t for t in fdi_topics.FDI_INPUT_TOPICS if t in reader.topics]
    if not in_topics:
        raise SourceError(f'{path}: no FDI input topic of the joint graph '
                          f'({", ".join(fdi_topics.FDI_INPUT_TOPICS)}); the bag has '
                          f'{sorted(reader.topics)} -- give a --mapping for a foreign bag')
    groups = _restrict({g for t in in_topics for g in fdi_topics.TOPIC_GROUPS[t]}, inputs)
    in_topics = [t for t in in_topics if set(fdi_topics.TOPIC_GROUPS[t]) & set(groups)]
    plan = _BagPlan('graph', in_topics, groups, None)

    def decode(m: BagMessage) -> list:
        try:
            return fdi_topics.decode(m.topic, m.msg)
        except _MALFORMED:
            # as the FDI node does: count the malformed message and skip it
            for g in fdi_topics.TOPIC_GROUPS[m.topic]:
                plan.malformed[g] = plan.malformed.get(g, 0) + 1
            return []
    plan.decode = decode
    return plan


def _foreign_plan(reader: BagReader, path: Path, mapping: SourceMapping,
                  inputs: Iterable[str] | None, params: FdiParams) -> _BagPlan:
    if mapping.kind != 'bag':
        raise SourceError(f'{mapping.source}: a CSV mapping cannot read the bag {path}')
    try:
        reader.check_topics(mapping.topics)
    except BagError as err:
        raise SourceError.from_bag_error(err) from err
    groups = _restrict(mapping.groups, inputs)
    fdec = ForeignDecoder(mapping, reader.topics, groups, _side_factors(mapping, params))
    return _BagPlan('foreign', sorted(fdec.plan), groups,
                    lambda m: fdec(m.topic, m.log_time_ns, m.msg))


def _with_malformed(rec: Recording, malformed: dict[str, int]) -> Recording:
    for g in rec.comm:
        rec.comm[g]['malformed'] = malformed.get(g, 0)
    return rec


def _graph_timing(rec: Recording, params: FdiParams) -> Timing:
    """A graph bag's timing: the FDI's grid; gaps are the samples no stream delivered."""
    av = [GROUP_NAMES.index(g) for g in rec.groups]
    none = (np.all(rec.comm_code[:, av] == COMM_MISSING, axis=1) if av and rec.n
            else np.zeros(rec.n, dtype=bool))
    edges = np.flatnonzero(np.diff(np.r_[0, none.astype(np.int8), 0]))
    runs = [(int(b), float(rec.t[a - 1] - rec.t[0]) if a else 0.0, int(b - a))
            for a, b in zip(edges[::2], edges[1::2])]
    return graph_timing(params.processing.sample_period_s, rec.n, runs)


def _read_fast(reader: BagReader, plan: _BagPlan, params: FdiParams, keep_raw: bool,
               path: Path) -> SourceData | None:
    """The vectorized read of a complete indexed graph MCAP (bit-identical), or None."""
    from joint_fdi.io import fast_bag
    fast = fast_bag.read_graph_bag(reader, plan.topics,
                                   tuple(g for g in GROUP_NAMES if g in set(plan.groups)),
                                   params, keep_raw, str(path))
    if fast is None:
        return None
    rec, raw, malformed = fast
    return SourceData(_with_malformed(rec, malformed), plan.kind, raw,
                      timing=_graph_timing(rec, params))


def _read_bag(path: Path, mapping: SourceMapping | None, params: FdiParams,
              inputs: Iterable[str] | None, keep_raw: bool,
              period_s: float | None) -> SourceData:
    reader = _open_bag(path)
    plan = (_graph_plan(reader, path, inputs) if mapping is None
            else _foreign_plan(reader, path, mapping, inputs, params))
    if plan.kind == 'graph' and reader.indexed:
        fast = _read_fast(reader, plan, params, keep_raw, path)
        if fast is not None:
            return fast
    keep = keep_raw and plan.kind == 'graph'
    raw, error, pending = [], None, []
    try:
        for m in _bag_messages(reader, plan.topics):
            if keep:
                raw.append(m)
            for g, stamp, vals in plan.decode(m):
                pending.append((stamp, g, vals, m.topic, m.log_time_ns))
    except SourceError as err:
        if not err.partial:
            raise
        error = err
    # in stamp order (stable): a recorder takes its topics' queues in turns, so the bag's
    # interleaving of topics is not the order in which the FDI node received them; within one
    # stamp the bag order is kept.  A message the node got later than the alignment window (a
    # delay fault) is therefore counted 'late' live but used here -- the only difference.
    pending.sort(key=lambda item: item[0])
    timing, col = None, _Collector(params, plan.groups)
    if plan.kind == 'foreign' and pending:
        pending, fit = _regrid(path, pending, period_s)
        timing = fit.timing
        col = _Collector(params, plan.groups, timing.period_s)
    pending = _to_end(pending, col)
    for stamp, g, vals, topic, log_ns in pending:
        try:
            col.push(g, stamp, vals)
        except AlignError as err:
            raise SourceError(f'{path}: message on {topic} at log time {log_ns} ns: '
                              f'{err}') from err
    rec = _with_malformed(col.recording(str(path)), plan.malformed)
    if timing is None:
        timing = _graph_timing(rec, params)
    return SourceData(rec, plan.kind, raw, error, timing)


def _to_end(pending: list, col: _Collector) -> list:
    """``pending`` (stamp-sorted) without the messages after the recording's end.

    The end of a recording (a cut bag) is not a communication loss: see
    :func:`joint_fdi.io.fast_align.end_slot`, which :func:`align_sorted` applies too.
    """
    period, wanted = col.aligner.period_ns, {GROUP_NAMES.index(g) for g in col.groups}
    last: dict[int, int] = {}
    for stamp, g, _vals, _topic, _log in pending:
        if g in wanted:
            last[g] = max(last.get(g, stamp), stamp)
    end = end_slot([slot_of(t, period) for t in last.values()], col.aligner.window)
    if end is None:
        return pending
    return [item for item in pending if slot_of(item[0], period) <= end]


def _fit(path: Path, t_s: np.ndarray, period_s: float | None, method: str) -> GridFit:
    """:func:`fit_grid` of ``t_s``; a :class:`TimingError` as :class:`SourceError`."""
    try:
        fit = fit_grid(t_s, period_s, method)
    except TimingError as err:
        raise SourceError(f'{path}: {err}') from err
    if period_s is not None:
        _check_rate(path, fit.timing.fitted_period_s, period_s)
    return fit


def _regrid(path: Path, pending: list, period_s: float | None) -> tuple[list, GridFit]:
    """A foreign bag's messages re-stamped onto the grid of its fullest stream (sorted)."""
    stamps = np.fromiter((p[0] for p in pending), np.int64, len(pending))
    groups = np.fromiter((p[1] for p in pending), np.int64, len(pending))
    topics = {int(g): t for _s, g, _v, t, _l in pending}
    try:
        new, fit = regrid_streams(stamps, groups, period_s, topics)
    except TimingError as err:
        raise SourceError(f'{path}: {err}') from err
    if period_s is not None:
        _check_rate(path, fit.timing.fitted_period_s, period_s)
    out = [(int(new[j]),) + tuple(pending[j][1:]) for j in range(len(pending))]
    out.sort(key=lambda item: item[0])
    return out, fit


def _side_factors(mapping: SourceMapping, params: FdiParams) -> dict[str, float]:
    """Per input the factor to the motor side (the gear ratio for a link-side motor angle)."""
    if mapping.motor_angle_side != 'link':
        return {}
    n = params.model.gear_ratio
    return {'theta_m': n, 'dtheta_m': n}


# ============================================================================== CSV logs
def _read_csv(path: Path, mapping: SourceMapping, params: FdiParams,
              inputs: Iterable[str] | None, period_s: float | None) -> SourceData:
    if mapping.kind != 'csv':
        raise SourceError(f'{mapping.source}: a topic mapping cannot read the CSV log {path}; '
                          'give time_column or sample_rate_hz and columns')
    groups = _restrict(mapping.groups, inputs)
    table = read_csv_columns(path, mapping, _side_factors(mapping, params))
    fit = _fit(path, table.t_s, period_s,
               'estimated' if mapping.time_column else 'declared')
    stamps = fit.stamps_ns()
    probe = Aligner(period_s=fit.timing.period_s, window_s=params.processing.align_window_s,
                    expected=groups)
    rows = np.arange(stamps.size, dtype=np.int64) * len(GROUP_NAMES)
    events = []
    for g in sorted(probe.expected):
        names = [INPUT_NAMES[i] for i in GROUP_INPUTS[g]]
        events.append((g, stamps, rows + g, np.column_stack([table.values[n] for n in names])))
    out = align_sorted(probe.period_ns, probe.window, sorted(probe.expected), events)
    extra = {'stamp_ns': out['k'] * probe.period_ns}
    if mapping.velocities:
        vel = np.full((out['k'].size, len(VELOCITY_NAMES)), np.nan)
        at = fit.slots - fit.slots[0]
        for j, name in enumerate(VELOCITY_NAMES):
            if name in table.values:
                vel[at, j] = table.values[name]
        extra['velocity'] = vel
        extra['velocity_use'] = mapping.velocity_use
    gs = tuple(g for g in GROUP_NAMES if g in set(groups))
    rec = Recording(t=out['t'], u=out['u'], valid=out['valid'], groups=gs, source=str(path),
                    comm=out['counts'], comm_code=out['code'], extra=extra, trace=None)
    return SourceData(rec, 'csv', timing=fit.timing)


def _check_rate(path: Path, dt: float, period: float) -> None:
    if abs(dt - period) > RATE_TOLERANCE * period:
        raise SourceError(f'{path}: the log is sampled every {dt:.6g} s but the FDI runs every '
                          f'{period:.6g} s (the period given); leave the period to the '
                          'recording (period_s=None) or use the log\'s')


def _period(period_s: float | None) -> float | None:
    if period_s is None:
        return None
    if isinstance(period_s, bool) or not isinstance(period_s, (int, float)) \
            or not (math.isfinite(period_s) and period_s > 0.0):
        raise SourceError(f'period_s must be a period > 0 s, got {period_s!r}')
    return float(period_s)


def read_source(path: str | Path, mapping: SourceMapping | str | Path | Mapping | None = None,
                params: FdiParams | None = None, inputs: Iterable[str] | None = None,
                keep_raw: bool = False, joint: int | None = None,
                period_s: float | None = None) -> SourceData:
    """Read any recording into a :class:`SourceData` (see :func:`load_recording`).

    A bag that breaks off does not raise here: ``SourceData.error`` holds the
    :class:`SourceError` and ``recording`` what was read before.  ``keep_raw`` keeps the input
    messages of a graph bag (for re-writing them unchanged).  ``joint`` substitutes the
    mapping's ``{joint}`` placeholder.  ``period_s`` None: CSV logs and foreign bags are on
    their own fitted grid (``SourceData.timing.period_s``; derive the FDI's processing with
    :func:`joint_fdi.core.rate.for_period`); given: on that period (the fitted one may differ
    by 1 % at most).  Graph bags are on the FDI's grid (``params``) in any case.
    """
    p = Path(path)
    params = params if params is not None else load_fdi_params()
    period_s = _period(period_s)
    m = None if mapping is None else load_mapping(mapping).for_joint(joint)
    if m is None and joint is not None:
        raise SourceError(f'{p}: --joint {joint} needs a mapping with a {{joint}} placeholder')
    if p.suffix.lower() == '.csv':
        if not p.is_file():
            raise SourceError(f'{p}: no such recording')
        if m is None:
            raise SourceError(f'{p}: a CSV log needs a column mapping (--mapping, see '
                              'config/mapping_csv_example.yaml)')
        return _read_csv(p, m, params, inputs, period_s)
    return _read_bag(p, m, params, inputs, keep_raw, period_s)


def load_recording(path: str | Path, mapping: SourceMapping | str | Path | Mapping | None = None,
                   params: FdiParams | None = None, inputs: Iterable[str] | None = None,
                   joint: int | None = None, period_s: float | None = None) -> Recording:
    """Any recording as a :class:`Recording` on its sample grid, with comm counts.

    Parameters
    ----------
    path
        A bag folder, ``.mcap`` or ``.db3`` (a bag; graph topics unless ``mapping`` is given)
        or a ``.csv`` log (needs ``mapping``).
    mapping
        Topic or column mapping: a YAML file, its parsed mapping or a :class:`SourceMapping`.
    params
        FDI parameters (alignment window, the gear ratio for a link-side motor angle; the
        sample period of graph bags); default: the shipped file.
    inputs
        Restrict to these FDI inputs (whole groups, e.g. ``q, theta_m, tau_j, i_q``).
    joint
        The joint substituted for the mapping's ``{joint}`` placeholder (multi-joint logs).
    period_s
        Put a CSV log or foreign bag on this period (s) instead of its fitted one.

    Raises
    ------
    SourceError
        Names the file and the problem.  For a bag that breaks off, ``err.partial`` is True and
        ``err.recording`` holds the recording of everything read before the break.
    """
    data = read_source(path, mapping, params, inputs, joint=joint, period_s=period_s)
    if data.error is not None:
        data.error.recording = data.recording
        raise data.error
    return data.recording


def comm_invalid(rec: Recording) -> np.ndarray:
    """Per sample: whether any available group was not valid (a communication flag)."""
    av = [GROUP_NAMES.index(g) for g in rec.groups]
    if not av:
        return np.zeros(rec.n, dtype=bool)
    return np.any(rec.comm_code[:, av] != COMM_OK, axis=1)
