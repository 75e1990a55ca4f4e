"""What one scenario's summary line says: its fault, its marks, detected, isolated.

The summary lines are those of ``summaries.jsonl``
(:func:`joint_fdi.evaluation.campaign.records.summarize`); each function here reads one of them
(or, :func:`mark_of`, the classes of one residual over a fault's runs).  The truth of the isolation
is :func:`expected_component`.
"""
from __future__ import annotations

from joint_fdi.core.signals import RESIDUALS
from joint_fdi.evaluation.detection_tables import NONE, PEAK, STEADY, STEADY_TOTAL_S

CURRENT_TARGETS = {'i1': 'current_sensor_1', 'i2': 'current_sensor_2', 'i3': 'current_sensor_3'}
SENSOR_TARGETS = {'q': 'link_encoder', 'theta_m': 'motor_encoder', 'tau_j': 'torque_sensor',
                  'u_dc': 'bus_voltage_sensor', 'i_q': 'current_sensor', **CURRENT_TARGETS}
ELECTRICAL = {'inverter_shutdown', 'switch_open', 'switch_closed', 'balanced_closed',
              'switch_short', 'balanced_short', 'switch_idle', 'phase_break', 'phase_short',
              'winding_short', 'side_current'}
MECHANICAL = {'gear_break', 'link_blocked', 'motor_blocked', 'friction_gain', 'torque_ripple',
              'bearing_wear', 'ratcheting'}
COMM_KINDS = {'msg_drop', 'msg_delay', 'msg_stale', 'msg_reorder', 'cable_break'}


def expected_component(kind: str, target: str) -> str:
    """The component a fault of ``kind`` on ``target`` belongs to (the isolation's truth).

    The DSP's i_q (software faults of the prototype) is a current measurement: its truth is
    the class ``current_sensor``, which any ``current_sensor_<k>`` verdict meets.
    """
    if kind in ELECTRICAL:
        return 'inverter_motor'
    if kind in MECHANICAL:
        return 'mechanics'
    if kind.startswith('bus_'):
        return 'power_source'
    if kind in COMM_KINDS:
        return f'comm:{target}'
    if kind.startswith('command_'):
        return 'command'
    return SENSOR_TARGETS.get(target, target)


def isolated_right(truth: str, verdict: str) -> bool:
    """The verdict names the faulty component alone (for a class truth, one of the class).

    A set verdict (``a|b``, :func:`joint_fdi.core.isolation.members`) is not isolated to the
    component, even when the faulty one is its first.
    """
    from joint_fdi.core.isolation import members
    ms = members(verdict or '')
    if len(ms) != 1:
        return False
    if truth == 'current_sensor':
        return ms[0].startswith('current_sensor')
    return ms[0] == truth


#: verdicts the identification may make specific (a class, or the mechanics that a torque-sensor
#: fault and a link-side load share when only the link balance sees it)
REFINABLE = {'position_torque_sensors', 'mechanics', 'unknown'}


def refined_verdict(s: dict) -> str:
    """The verdict after fault identification (the two-stage isolation, offline only).

    Where the signature rules leave a class or ``mechanics`` and the identification's best
    hypothesis names one component, that component; likewise where they leave a set and the
    identification names one of its members; otherwise the signature verdict.
    """
    from joint_fdi.core.isolation import SEP, members
    verdict = s.get('verdict') or ''
    est = (s.get('identification') or {}).get('estimate') or {}
    comp = est.get('component') or ''
    if not comp or comp in REFINABLE or comp.startswith('comm:'):
        return verdict
    if verdict in REFINABLE or (SEP in verdict and comp in members(verdict)):
        # a class, the mechanics, or a set the identification picks one member of
        return comp
    return verdict


def fault_key(s: dict) -> tuple[str, str] | None:
    """``(kind, target)`` of a summary's fault, None for a fault-free run."""
    fault = (s.get('scenario') or {}).get('fault')
    if not fault:
        return None
    return str(fault.get('kind')), str(fault.get('target'))


def variant(s: dict) -> str:
    """The FDI variant of a summary (``full`` when not recorded)."""
    return str((s.get('scenario') or {}).get('variant') or 'full')


def magnitude(s: dict):
    """The fault's magnitude (None for a kind without size)."""
    return ((s.get('scenario') or {}).get('fault') or {}).get('magnitude')


def residual_class(s: dict, name: str) -> str:
    """'steady', 'peak', 'none' or 'n/a' of one residual in one scenario summary."""
    mark = ((s.get('residuals') or {}).get(name) or {}).get('class')
    return {STEADY: 'steady', PEAK: 'peak', 'n/a': 'n/a'}.get(mark, 'none')


def delays(s: dict) -> list[float]:
    """Delays (s) from the onset to each residual's first flag after it."""
    return [float(e['delay_s']) for e in (s.get('residuals') or {}).values()
            if e.get('delay_s') is not None]


def _window_s(s: dict) -> float:
    sc = s.get('scenario') or {}
    onset = sc.get('onset_s')
    return float(sc.get('duration_s') or 0.0) - float(onset or 0.0)


def comm_seen(s: dict) -> bool:
    """The communication checks saw the fault steadily.

    The samples with a stream missing after the onset add up to the steady rule's total
    (``>= 0.1 s``).
    """
    w = _window_s(s)
    return any(float(v) * w >= STEADY_TOTAL_S - 1e-9 for v in (s.get('comm_after') or {}).values())


def false_flags(s: dict) -> int:
    """The number of false flags before the onset (a count or a mapping with ``count``)."""
    ff = s.get('false_flags') or {}
    return int(ff.get('count', 0) if isinstance(ff, dict) else ff)


def structurally_detectable(s: dict) -> bool | None:
    """Whether the scenario's fault is structurally detectable with its variant's signals.

    :func:`joint_fdi.evaluation.structural_model.detectable` (None: a communication fault, an
    unknown variant or fault -- the structure says nothing then).
    """
    from joint_fdi.evaluation.campaign.scenarios import VARIANTS
    from joint_fdi.evaluation.structural_model import StructuralModelError, detectable
    sc = s.get('scenario') or {}
    f = sc.get('fault') or {}
    var = sc.get('variant', 'full')
    if not f.get('kind') or var not in VARIANTS:
        return None
    try:
        return detectable(f['kind'], f.get('target', ''), VARIANTS[var])
    except StructuralModelError:
        return None


def observable(s: dict) -> bool | None:
    """Whether the fault can be seen at all (None: not recorded).

    It changed a measured signal beyond noise (the fault-free twin's comparison), and it is
    structurally detectable with the variant's signals (:func:`structurally_detectable`): a
    fault whose equations all lie outside the over-determined part of the model moves the
    signals, but consistently with the model for some value of the unknowns.
    """
    ob = s.get('observability')
    if not isinstance(ob, dict):
        return None
    return bool(ob.get('observable')) and structurally_detectable(s) is not False


def lasting_change(s: dict) -> bool:
    """The fault's change of the signals lasts (a steady flag is asked for), or is not recorded.

    False for a transient change (e.g. a single-sample peak).
    """
    ob = s.get('observability')
    return not isinstance(ob, dict) or ob.get('change', STEADY) == STEADY


def detected_steady(s: dict) -> bool:
    """A residual flagged steadily, or the communication checks saw a stream missing."""
    return any(residual_class(s, r.name) == 'steady' for r in RESIDUALS) or comm_seen(s)


def detected_any(s: dict) -> bool:
    """Detected at all (a steady flag, a short peak or a missing stream)."""
    return any(residual_class(s, r.name) in ('steady', 'peak') for r in RESIDUALS) \
        or comm_seen(s)


def detected_as_asked(s: dict) -> bool:
    """Detected as the change asks: steadily where it lasts, at least a peak where transient.

    A steady flag cannot follow from a one-sample fault.
    """
    return detected_steady(s) or (not lasting_change(s) and detected_any(s))


def peak_ratio(s: dict, name: str) -> float | None:
    """Max |r|/threshold of a residual after the onset (None: not recorded / evaluated)."""
    v = (s.get('peak_ratio') or {}).get(name)
    return None if not v else v[0]


def mark_of(classes: list[str]) -> tuple[str, float]:
    """The table mark of one residual (or column) over a fault's scenarios, and the share detected.

    ``✓`` steady in at least half, ``✓*`` detected in at least half, else ``-``.
    """
    n = len(classes)
    steady = sum(c == 'steady' for c in classes)
    seen = sum(c in ('steady', 'peak') for c in classes)
    if n and steady and steady * 2 >= n:
        mark = STEADY
    elif n and seen and seen * 2 >= n:
        mark = PEAK
    else:
        mark = NONE
    return mark, seen / n if n else 0.0
