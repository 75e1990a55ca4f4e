"""The fault catalogue: every fault of thesis chapter 3 / section 4.2 as a typed, validated spec.

A :class:`FaultSpec` names a ``kind`` (the rows of :data:`KINDS`), a ``target`` (which sensor,
switch, phase, ...), a ``magnitude`` in the kind's SI unit, a start time and a duration (``None``:
permanent), a time profile (thesis 3.1) and the kind's auxiliary fields (``aux``: ADC bit, ripple
window, ...).  Every value is checked on construction by :func:`make_spec`; a bad field raises
:class:`FaultError` naming it, so nothing half-valid ever reaches a schedule.

Time profiles (the fault's size ``m`` relative to the healthy value ``h`` of its kind):

- ``abrupt``: ``h + (m - h)`` for ``start <= t < end``;
- ``drift``: ``h + (m - h) min(1, rate (t - start) / |m - h|)`` -- it builds up at ``rate``
  (magnitude units per second) until it reaches ``m``;
- ``intermittent``: ``m`` during on-intervals, ``h`` during off-intervals, their lengths drawn
  uniformly from ``[1 - jitter, 1 + jitter]`` times ``on_s`` / ``off_s`` by a generator seeded
  with ``seed`` (a loose contact), starting with an on-interval.

Faults without a size (hold, break, blocked, ...) only take ``abrupt`` and ``intermittent``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import math
import re
from typing import Any

from joint_msgs_py.names import SENSOR_TOPIC_NAMES

SENSORS = ('q', 'theta_m', 'tau_j', 'i1', 'i2', 'i3', 'u_dc')
ANALOG_SENSORS = ('tau_j', 'i1', 'i2', 'i3', 'u_dc')
ENCODERS = ('q', 'theta_m')
SWITCHES = ('s1', 's2', 's3', 's4', 's5', 's6')
PHASES = ('ab', 'bc', 'ca')
TERMINALS = ('a', 'b', 'c')
#: the sensor topics by their short names (the comm faults' targets)
SENSOR_TOPICS = tuple(SENSOR_TOPIC_NAMES.values())
PROFILES = ('abrupt', 'drift', 'intermittent')
_ID = re.compile(r'[A-Za-z0-9_.-]{1,64}')
#: signal unit of each sensor target
SENSOR_UNITS = {'q': 'rad', 'theta_m': 'rad', 'tau_j': 'N m', 'i1': 'A', 'i2': 'A', 'i3': 'A',
                'u_dc': 'V'}
#: largest offset/peak/noise that still makes physical sense per sensor (signal unit)
SENSOR_SPAN = {'q': 2 * math.pi, 'theta_m': 1000.0, 'tau_j': 1000.0, 'i1': 100.0,
               'i2': 100.0, 'i3': 100.0, 'u_dc': 1000.0}


class FaultError(ValueError):
    """A fault spec or schedule is invalid; ``field`` names the offending field."""

    def __init__(self, field_name: str, reason: str) -> None:
        super().__init__(f'{field_name}: {reason}')
        self.field = field_name
        self.reason = reason


@dataclass(frozen=True)
class Aux:
    """An auxiliary field of a kind: unit, range, default, integer or not."""

    unit: str
    lo: float
    hi: float
    default: float
    integer: bool = False
    text: str = ''


@dataclass(frozen=True)
class Kind:
    """One row of the catalogue."""

    name: str
    group: str            # sensor | adc | current | position | torque | inverter | motor |
    #                       mechanics | power | comm
    acts_in: str          # 'sensors', 'plant' or 'comm' (where the graph applies it)
    targets: tuple
    unit: str             # unit of the magnitude ('' = the sensor's signal unit)
    lo: float | None      # magnitude range (None: from SENSOR_SPAN of the target)
    hi: float | None
    healthy: float        # the magnitude that means "no fault"
    sized: bool           # has a size (drift allowed)
    text: str
    thesis: str
    default: float = 1.0  # magnitude when the request gives none
    aux: dict = field(default_factory=dict)
    slot: str = ''        # kinds sharing a slot on the same target may not overlap in time

    def magnitude_range(self, target: str) -> tuple[float, float]:
        if self.lo is None:
            span = SENSOR_SPAN[target]
            return (0.0 if self.name == 'sensor_noise' else -span), span
        return self.lo, self.hi

    def magnitude_unit(self, target: str) -> str:
        return SENSOR_UNITS.get(target, '-') if self.unit == '' else self.unit


def _k(name, group, acts_in, targets, unit, lo, hi, healthy, sized, text, thesis, **kw) -> Kind:
    kw.setdefault('slot', group)
    return Kind(name, group, acts_in, tuple(targets), unit, lo, hi, healthy, sized, text,
                thesis, **kw)


_KINDS = [
    # ---- general sensor faults (4.2.1): behind the sensor model, before the controller
    _k('sensor_gain', 'sensor', 'sensors', SENSORS, '-', -100.0, 100.0, 1.0, True,
       'amplification: output multiplied by the magnitude', '3.2.6, 4.2.1 Fig. 4.14',
       default=2.0),
    _k('sensor_offset', 'sensor', 'sensors', SENSORS, '', None, None, 0.0, True,
       'offset added to the output', '3.2.6, 4.2.1 Fig. 4.15', default=0.02),
    _k('sensor_noise', 'sensor', 'sensors', SENSORS, '', None, None, 0.0, True,
       'extra white noise, standard deviation = magnitude', '3.2.6, 4.2.1 Fig. 4.16',
       default=0.01),
    _k('sensor_hold', 'sensor', 'sensors', SENSORS, '-', 1.0, 1.0, 0.0, False,
       'output holds the last valid value', '4.2.1 Fig. 4.17'),
    _k('sensor_zero', 'sensor', 'sensors', SENSORS, '-', 1.0, 1.0, 0.0, False,
       'shutdown: output is zero', '4.2.1 Fig. 4.17'),
    _k('sensor_peak', 'sensor', 'sensors', SENSORS, '', None, None, 0.0, False,
       'single-sample peak: magnitude added to the first sample of each active interval',
       '3.2.6 Fig. 3.5', default=0.1),
    _k('sensor_drift', 'sensor', 'sensors', SENSORS, '', None, None, 0.0, False,
       'drifting offset: grows by magnitude (signal unit per s) while active',
       '3.1 Fig. 3.2, 3.2.8', default=0.01),
    _k('sensor_calibration', 'sensor', 'sensors', SENSORS, '-', -100.0, 100.0, 1.0, True,
       'constant (calibration/mounting) fault: gain = magnitude, plus aux offset',
       '3.2.6 constant fault', aux={'offset': Aux('signal unit', -1000.0, 1000.0, 0.0)},
       default=1.05),
    # ---- ADC (3.2.5)
    _k('adc_bit_stuck', 'adc', 'sensors', ANALOG_SENSORS, '-', 1.0, 1.0, 0.0, False,
       'lost bit: bit aux.bit of the ADC code stuck at aux.level (0 low, 1 high)', '3.2.5',
       aux={'bit': Aux('-', 0, 31, 0, True, 'bit index, 0 = LSB'),
            'level': Aux('-', 0, 1, 1, True, '0 stuck low, 1 stuck high')}, slot='sensor'),
    # ---- current sensor (3.2.7)
    _k('current_burned', 'current', 'sensors', ('i1', 'i2', 'i3'), '-', 1.0, 1.0, 0.0, False,
       'burned current sensor: no valid output (zero)', '3.2.7', slot='sensor'),
    # ---- position sensors (3.2.8, 4.2.1)
    _k('encoder_skip', 'position', 'sensors', ENCODERS, '-', 1.0, 1.0, 0.0, False,
       'skip increment: decoder frozen, offset reset at the next rising Z flank',
       '4.2.1 Fig. 4.18', slot='decoder'),
    _k('encoder_line_loss', 'position', 'sensors', ENCODERS, '-', 1.0, 1.0, 0.0, False,
       'loss of line aux.line (0 A, 1 B, 2 Z): held LOW, acting through the decoder; the '
       'offset does not reset', '3.2.8, 4.2.1 Fig. 4.19/4.20',
       aux={'line': Aux('-', 0, 2, 0, True, '0 A, 1 B, 2 Z')}, slot='decoder'),
    _k('position_shift', 'position', 'sensors', ENCODERS, 'rad/s', -10.0, 10.0, 0.0, False,
       'drifting position shift: offset growing at magnitude rad/s (sensor slipping)',
       '3.2.8', default=0.01),
    # ---- torque sensor (3.2.9)
    _k('torque_positioning', 'torque', 'sensors', ('tau_j',), 'rad', -1.5, 1.5, 0.0, True,
       'positioning (mounting) fault: axis misaligned by magnitude rad, reading scaled by '
       'cos(magnitude)', '3.2.9',
       default=0.3, slot='sensor'),
    _k('torque_overrange', 'torque', 'sensors', ('tau_j',), 'N m', -1000.0, 1000.0, 0.0,
       False, 'over-range deformation: once |tau_J*| exceeds aux.range, the reading keeps an '
       'offset of magnitude and gain aux.gain', '3.2.9',
       aux={'range': Aux('N m', 0.0, 1e4, 30.0), 'gain': Aux('-', 0.0, 10.0, 1.0)},
       default=2.0, slot='sensor'),
    # ---- inverter (3.2.11, 4.2.2)
    _k('inverter_shutdown', 'inverter', 'plant', ('inverter',), '-', 1.0, 1.0, 0.0, False,
       'all MOSFET drivers off: motor torque only from the BEMF through the diodes',
       '4.2.2 Figs. 4.21-4.23'),
    _k('switch_open', 'inverter', 'plant', SWITCHES, '-', 1.0, 1.0, 0.0, False,
       'single switch cannot be gated (stays open; diode conducts)', '4.2.2 Fig. 4.24'),
    _k('switch_closed', 'inverter', 'plant', SWITCHES, '-', 1.0, 1.0, 0.0, False,
       'single switch always closed', '4.2.2 Figs. 4.25/4.26'),
    _k('balanced_closed', 'inverter', 'plant', ('odd', 'even'), '-', 1.0, 1.0, 0.0, False,
       'switches 1,3,5 (odd) or 2,4,6 (even) always closed', '4.2.2'),
    _k('switch_short', 'inverter', 'plant', SWITCHES, '-', 1.0, 1.0, 0.0, False,
       'single switch bridged (equivalent to switch_closed)', '3.2.11 Fig. 3.8c, 4.2.2'),
    _k('balanced_short', 'inverter', 'plant', ('odd', 'even'), '-', 1.0, 1.0, 0.0, False,
       'switches 1,3,5 or 2,4,6 bridged (equivalent to balanced_closed)',
       '3.2.11 Fig. 3.8d, 4.2.2'),
    _k('switch_idle', 'inverter', 'plant', SWITCHES, '-', 1.0, 1.0, 0.0, False,
       'switch decoupled: open without its free-wheeling diode', '3.2.11 Fig. 3.8e, 4.2.2'),
    # ---- motor (3.2.4, 4.2.3)
    _k('phase_break', 'motor', 'plant', PHASES, '-', 1.0, 1.0, 0.0, False,
       'break of phase: no current in the phase (i_ab = 0 for ab)', '4.2.3 Figs. 4.27/4.28'),
    _k('phase_short', 'motor', 'plant', PHASES, '-', 1.0, 1.0, 0.0, False,
       'phase-to-phase short: terminals bridged, v_ab = 0 for ab', '4.2.3 Figs. 4.29-4.31',
       slot='terminals'),
    _k('winding_short', 'motor', 'plant', PHASES, '-', 0.0, 0.9, 0.0, True,
       'turn-to-turn short: magnitude = share of the phase turns shorted', '3.2.4',
       default=0.3),
    _k('side_current', 'motor', 'plant', TERMINALS, 'ohm', 0.01, 1e9, 1e9, False,
       'insulation fault: leak of magnitude ohm from the terminal to the grounded housing; '
       'line currents no longer sum to zero', '3.2.4', default=10.0, slot='leak'),
    # ---- mechanics (3.2.1-3.2.2, 4.2.4)
    _k('gear_break', 'mechanics', 'plant', ('gear',), '-', 1.0, 1.0, 0.0, False,
       'gear train broken: tau_J = tau_D = 0, link swings freely', '4.2.4 Figs. 4.32/4.33',
       slot='coupling'),
    _k('link_blocked', 'mechanics', 'plant', ('link',), '-', 1.0, 1.0, 0.0, False,
       'link blocked: dq/dt = 0, tau_J grows', '4.2.4 Figs. 4.34/4.35', slot='coupling'),
    _k('motor_blocked', 'mechanics', 'plant', ('motor',), '-', 1.0, 1.0, 0.0, False,
       'motor blocked: dtheta_m/dt = 0, link oscillates damped', '4.2.4 Figs. 4.36/4.37',
       slot='coupling'),
    _k('friction_gain', 'mechanics', 'plant', ('motor', 'link'), '-', 0.0, 1000.0, 1.0, True,
       'friction multiplied by magnitude', '4.2.4 Fig. 4.38', default=100.0, slot='friction'),
    _k('torque_ripple', 'mechanics', 'plant', ('motor',), '-', 0.0, 1000.0, 0.0, True,
       'position-dependent friction: factor 1 + magnitude inside a raised-cosine window of '
       'aux.width rad around motor angle aux.position (mod 2 pi)', '4.2.4 Fig. 4.39',
       aux={'position': Aux('rad', 0.0, 2 * math.pi, 0.0),
            'width': Aux('rad', 1e-3, 2 * math.pi, 1.0)}, default=5.0, slot='ripple'),
    _k('bearing_wear', 'mechanics', 'plant', ('motor',), 'N m', 0.0, 10.0, 0.0, True,
       'bearing wear: periodic motor-side torque of magnitude N m, aux.order cycles per motor '
       'revolution (use drift for growing wear)', '3.2.1',
       aux={'order': Aux('-', 0.5, 100.0, 7.0)}, default=0.05, slot='wear'),
    _k('ratcheting', 'mechanics', 'plant', ('gear',), 'N m', 0.1, 1e4, 0.0, False,
       'ratcheting: when |tau_J| exceeds magnitude the teeth slip by aux.step rad (link side), '
       'a momentary torque release', '3.2.2',
       aux={'step': Aux('rad', 1e-4, 0.5, 0.02)}, default=20.0, slot='coupling'),
    # ---- power source (3.2.10)
    _k('bus_noise', 'power', 'plant', ('bus',), 'V', 0.0, 100.0, 0.0, True,
       'supply noise: bus voltage deviation with standard deviation magnitude V, per period',
       '3.2.10', default=2.0, slot='bus_noise'),
    _k('bus_drop', 'power', 'plant', ('bus',), '-', 0.0, 1.0, 0.0, True,
       'overload: bus voltage drops by the share magnitude', '3.2.10', default=0.3,
       slot='bus_level'),
    _k('bus_shutdown', 'power', 'plant', ('bus',), '-', 1.0, 1.0, 0.0, False,
       'power source off: bus voltage 0', '3.2.10', slot='bus_level'),
    # ---- software and communication
    _k('msg_drop', 'comm', 'comm', SENSOR_TOPICS, '-', 0.0, 1.0, 0.0, False,
       'sensor messages dropped with probability magnitude (seeded)', '3.2.3, comm',
       default=0.5, aux={'seed': Aux('-', 0, 2 ** 31 - 1, 0, True)}),
    _k('msg_delay', 'comm', 'comm', SENSOR_TOPICS, 's', 1e-4, 10.0, 0.0, False,
       'sensor messages delivered magnitude s late (rounded to whole periods)', 'comm',
       default=0.005),
    _k('msg_stale', 'comm', 'comm', SENSOR_TOPICS, '-', 1.0, 1.0, 0.0, False,
       'stale: the last message before the fault repeated (value and stamp)', 'comm'),
    _k('msg_reorder', 'comm', 'comm', SENSOR_TOPICS, '-', 1.0, 1.0, 0.0, False,
       'consecutive messages swapped in pairs', 'comm'),
    _k('cable_break', 'comm', 'comm', SENSOR_TOPICS, '-', 1.0, 1.0, 0.0, False,
       'cable break: the sensor is silent', '3.2.3'),
    _k('command_late', 'comm', 'plant', ('command',), 's', 1e-4, 10.0, 0.0, False,
       'controller command applied magnitude s late (whole periods)', 'comm', default=0.005),
    _k('command_missing', 'comm', 'plant', ('command',), '-', 1.0, 1.0, 0.0, False,
       'controller commands lost: the drive holds the last one', 'comm'),
]
KINDS: dict[str, Kind] = {k.name: k for k in _KINDS}


@dataclass(frozen=True)
class FaultSpec:
    """One validated fault (build with :func:`make_spec`)."""

    id: str
    kind: str
    target: str
    magnitude: float
    start_s: float
    duration_s: float | None
    profile: str = 'abrupt'
    rate: float = 0.0
    on_s: float = 0.0
    off_s: float = 0.0
    jitter: float = 0.0
    seed: int = 0
    aux: tuple = ()           # sorted (name, value) pairs

    @property
    def end_s(self) -> float:
        return math.inf if self.duration_s is None else self.start_s + self.duration_s

    def aux_value(self, name: str) -> float:
        return dict(self.aux).get(name, KINDS[self.kind].aux[name].default)

    def to_dict(self) -> dict:
        d = {'id': self.id, 'kind': self.kind, 'target': self.target,
             'magnitude': self.magnitude, 'start_s': self.start_s,
             'duration_s': self.duration_s, 'profile': self.profile}
        if self.profile == 'drift':
            d['rate'] = self.rate
        if self.profile == 'intermittent':
            d.update(on_s=self.on_s, off_s=self.off_s, jitter=self.jitter, seed=self.seed)
        if self.aux:
            d['aux'] = dict(self.aux)
        return d


FIELDS = ('id', 'kind', 'target', 'magnitude', 'start_s', 'duration_s', 'profile', 'rate',
          'on_s', 'off_s', 'jitter', 'seed', 'aux')


def _real(name: str, v: Any, lo: float | None = None, hi: float | None = None) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        if isinstance(v, str):
            try:
                v = float(v)
            except ValueError:
                raise FaultError(name, f'must be a number, got {v!r}') from None
        else:
            raise FaultError(name, f'must be a number, got {type(v).__name__}')
    v = float(v)
    if not math.isfinite(v):
        raise FaultError(name, f'must be finite, got {v}')
    if lo is not None and v < lo:
        raise FaultError(name, f'must be >= {lo:g}, got {v:g}')
    if hi is not None and v > hi:
        raise FaultError(name, f'must be <= {hi:g}, got {v:g}')
    return v


def _kind_and_target(d: dict) -> tuple[Kind, str]:
    """Return the fault kind and its target named by the fields ``d``."""
    kind_name = d.get('kind')
    if not isinstance(kind_name, str) or kind_name not in KINDS:
        raise FaultError('kind', f'unknown fault kind {kind_name!r} (known: '
                         f'{", ".join(KINDS)})')
    kind = KINDS[kind_name]
    target = d.get('target', kind.targets[0] if len(kind.targets) == 1 else None)
    if not isinstance(target, str) or target not in kind.targets:
        raise FaultError('target', f'{target!r} is not a target of {kind_name} (one of '
                         f'{", ".join(kind.targets)})')
    return kind, target


def _duration(d: dict) -> float | None:
    """Return the fault's duration (s), None for a permanent fault."""
    dur = d.get('duration_s')
    if dur is None or dur == 'permanent' or (isinstance(dur, float) and math.isinf(dur)
                                             and dur > 0):
        return None
    dur = _real('duration_s', dur, 0.0)
    if dur <= 0.0:
        raise FaultError('duration_s', 'must be > 0 s (or omitted for permanent)')
    return dur


def _drift_rate(d: dict, kind: Kind, profile: str) -> float:
    """Return the drift rate (magnitude units per s); 0 for the other profiles."""
    if profile != 'drift':
        if d.get('rate') not in (None, 0, 0.0):
            raise FaultError('rate', 'only the drift profile takes a rate')
        return 0.0
    if not kind.sized:
        raise FaultError('profile', f'{kind.name} has no size that could drift')
    rate = _real('rate', d.get('rate'), 0.0)
    if rate <= 0.0:
        raise FaultError('rate', 'drift needs a rate > 0 (magnitude units per s)')
    return rate


def _intermittence(d: dict, profile: str) -> tuple[float, float, float, int]:
    """Return ``(on_s, off_s, jitter, seed)`` of an intermittent fault; zeros otherwise."""
    if profile != 'intermittent':
        for name in ('on_s', 'off_s', 'jitter', 'seed'):
            if d.get(name) not in (None, 0, 0.0):
                raise FaultError(name, 'only the intermittent profile takes on_s/off_s/'
                                       'jitter/seed')
        return 0.0, 0.0, 0.0, 0
    on_s = _real('on_s', d.get('on_s'), 1e-3, 3600.0)
    off_s = _real('off_s', d.get('off_s'), 1e-3, 3600.0)
    jitter = _real('jitter', d.get('jitter', 0.0), 0.0, 0.99)
    seed = d.get('seed', 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2 ** 31:
        raise FaultError('seed', f'must be an integer in [0, 2^31), got {seed!r}')
    return on_s, off_s, jitter, seed


def _aux_fields(d: dict, kind: Kind) -> dict[str, float]:
    """Return the kind-specific ``aux`` fields, validated against the kind's ranges."""
    aux_in = d.get('aux') or {}
    if not isinstance(aux_in, dict):
        raise FaultError('aux', f'must be a mapping, got {type(aux_in).__name__}')
    aux = {}
    for name, v in aux_in.items():
        if name not in kind.aux:
            raise FaultError(f'aux.{name}', f'not a field of {kind.name} (its aux fields: '
                             f'{", ".join(kind.aux) or "none"})')
        a = kind.aux[name]
        val = _real(f'aux.{name}', v, a.lo, a.hi)
        if a.integer:
            if val != int(val):
                raise FaultError(f'aux.{name}', f'must be an integer, got {v!r}')
            val = int(val)
        aux[name] = val
    return aux


def make_spec(d: dict, default_id: str = '', now_s: float = 0.0) -> FaultSpec:
    """Validate a mapping of fields into a :class:`FaultSpec` (raises :class:`FaultError`).

    ``start_s`` defaults to ``now_s``; ``duration_s`` of ``None``/missing/'permanent' means
    permanent; ``magnitude`` defaults to the kind's default.
    """
    if not isinstance(d, dict):
        raise FaultError('fault', f'must be a mapping of fields, got {type(d).__name__}')
    unknown = sorted(set(d) - set(FIELDS))
    if unknown:
        raise FaultError(unknown[0], f'unknown field (known: {", ".join(FIELDS)})')
    kind, target = _kind_and_target(d)
    lo, hi = kind.magnitude_range(target)
    mag = _real('magnitude', d.get('magnitude', kind.default), lo, hi)
    start = _real('start_s', d.get('start_s', now_s), 0.0)
    dur = _duration(d)
    profile = d.get('profile', 'abrupt')
    if profile not in PROFILES:
        raise FaultError('profile', f'unknown profile {profile!r} (one of {", ".join(PROFILES)})')
    rate = _drift_rate(d, kind, profile)
    on_s, off_s, jitter, seed = _intermittence(d, profile)
    aux = _aux_fields(d, kind)
    fid = d.get('id', default_id)
    if not isinstance(fid, str) or not _ID.fullmatch(fid):
        raise FaultError('id', f'must be 1-64 characters of [A-Za-z0-9_.-], got {fid!r}')
    return FaultSpec(id=fid, kind=kind.name, target=target, magnitude=mag, start_s=start,
                     duration_s=dur, profile=profile, rate=rate, on_s=on_s, off_s=off_s,
                     jitter=jitter, seed=int(seed), aux=tuple(sorted(aux.items())))


def slots(spec: FaultSpec) -> set[str]:
    """Resources the fault occupies; two faults sharing one may not overlap in time."""
    kind = KINDS[spec.kind]
    if kind.group == 'inverter':
        if spec.target == 'inverter':
            return {f'switch.{s}' for s in SWITCHES}
        if spec.target in ('odd', 'even'):
            first = 1 if spec.target == 'odd' else 2
            return {f'switch.s{n}' for n in range(first, 7, 2)}
        return {f'switch.{spec.target}'}
    if kind.group == 'motor' and kind.slot == 'motor':
        return {f'phase.{spec.target}'}
    return {f'{kind.slot}.{spec.target}'}


def overlap(a: FaultSpec, b: FaultSpec) -> bool:
    """True when the two faults' active windows intersect."""
    return a.start_s < b.end_s and b.start_s < a.end_s


#: limits of the reference joint (joint-parameters.md), used until a run's parameters are known
DEFAULT_LIMITS = {'adc_bits': {'tau_j': 16, 'i1': 12, 'i2': 12, 'i3': 12, 'u_dc': 12},
                  'period_s': 0.001}


def limits_from_params(d: dict) -> dict:
    """ADC bits and control period from a run's parameter mapping (``to_dict`` layout)."""
    try:
        sens = d['sensors']
        cur = int(sens['current']['bits'])
        return {'adc_bits': {'tau_j': int(sens['torque']['analog']['bits']), 'i1': cur,
                             'i2': cur, 'i3': cur, 'u_dc': int(sens['bus_voltage']['bits'])},
                'period_s': 1.0 / float(d['controller']['rate_hz'])}
    except (KeyError, TypeError, ValueError, ZeroDivisionError) as err:
        raise FaultError('parameters', f'run parameters lack {err}') from None


def check_limits(spec: FaultSpec, limits: dict = DEFAULT_LIMITS) -> None:
    """Checks that need the joint's parameters (FaultError naming the field)."""
    if spec.kind == 'adc_bit_stuck':
        bits = limits['adc_bits'][spec.target]
        if spec.aux_value('bit') >= bits:
            raise FaultError('aux.bit', f'the {spec.target} ADC has {bits} bits (0..{bits - 1})')
    if spec.kind in ('msg_delay', 'command_late') and spec.magnitude < limits['period_s']:
        raise FaultError('magnitude', f'a delay must be at least one control period '
                         f'({limits["period_s"]:g} s)')


def replace_spec(spec: FaultSpec, **changes) -> FaultSpec:
    """A copy of ``spec`` with fields changed and re-validated."""
    d = spec.to_dict()
    d.update(changes)
    return make_spec(d)


__all__ = ['FaultError', 'FaultSpec', 'KINDS', 'Kind', 'Aux', 'make_spec', 'slots', 'overlap',
           'replace_spec', 'check_limits', 'limits_from_params', 'DEFAULT_LIMITS', 'SENSORS',
           'SWITCHES', 'PHASES', 'SENSOR_TOPICS', 'FIELDS', 'PROFILES']
