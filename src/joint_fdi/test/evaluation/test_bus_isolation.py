"""The bus: a real change of the supply against an error of its reading, end to end.

Simulated runs of the reference joint with the shipped thresholds: the bus fit (est_u_dc,
est_u_bus) tells the power source from the bus-voltage sensor where the line-current observer
alone could not (a reading error of a few volts moves the currents by less than the observer's
threshold; a real drop moves none of the observer on the reading).
"""
from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from joint_faults.schedule import Schedule
from joint_fdi.core.detector import FdiCore
from joint_fdi.core.params import load_fdi_params
from joint_fdi.core.signals import RESIDUAL_INDEX as RI
from joint_fdi.core.thresholds import Thresholds
from joint_fdi.evaluation.simulated_runs import recording_from_sim, simulate_plant
from joint_sim.params import load_params

ONSET_S = 1.0


def _run(fault: dict | None, trajectory: str = 'thesis'):
    p = load_params(overrides={'trajectory.kind': trajectory, 'sim.seed': 1})
    sched = None if fault is None else Schedule.from_dict(
        {'faults': [{'id': 'x', 'start_s': ONSET_S, **fault}]})
    res, _ = simulate_plant(p, 'nominal', 2.5, sched)
    rec = recording_from_sim(res)
    return FdiCore(load_fdi_params(), Thresholds.load(), rec.groups).run_recording(rec)


def _verdict(out) -> str:
    after = [v for t, v in zip(out.t, out.verdict) if t > ONSET_S and v]
    return Counter(after).most_common(1)[0][0] if after else ''


def test_fault_free_bus_fit_is_silent():
    out = _run(None)
    for name in ('est_u_dc', 'est_u_bus'):
        assert not out.flags[:, RI[name]].any()
        assert np.nanmax(out.residuals[:, RI[name]]) == 0.0


@pytest.mark.parametrize('fault, verdict, flagged', [
    ({'kind': 'bus_drop', 'target': 'bus', 'magnitude': 0.15}, 'power_source', 'est_u_bus'),
    ({'kind': 'bus_shutdown', 'target': 'bus'}, 'power_source', 'est_u_bus'),
    ({'kind': 'sensor_offset', 'target': 'u_dc', 'magnitude': 2.5}, 'bus_voltage_sensor',
     'est_u_dc'),
    ({'kind': 'sensor_gain', 'target': 'u_dc', 'magnitude': 1.1}, 'bus_voltage_sensor',
     'est_u_dc'),
])
def test_the_bus_fit_names_the_supply_or_its_reading(fault, verdict, flagged):
    out = _run(fault)
    assert _verdict(out) == verdict
    other = 'est_u_dc' if flagged == 'est_u_bus' else 'est_u_bus'
    assert out.flags[:, RI[flagged]].any() and not out.flags[:, RI[other]].any()
    assert not out.flags[out.t < ONSET_S].any()


@pytest.mark.parametrize('fault, right', [
    ({'kind': 'bus_noise', 'target': 'bus', 'magnitude': 2.0}, 'power_source'),
    ({'kind': 'sensor_noise', 'target': 'u_dc', 'magnitude': 1.5}, 'bus_voltage_sensor'),
])
def test_noise_on_the_bus_is_never_blamed_on_the_other(fault, right):
    """Zero-mean noise over the fit's window leaves a share the winding's tolerance (a warm
    winding changes what the currents explain) covers: no share flags, and the verdict is the
    right one or both -- never the other alone."""
    out = _run(fault)
    assert _verdict(out) in (right, 'power_source|bus_voltage_sensor')
    wrong = 'est_u_dc' if right == 'power_source' else 'est_u_bus'
    assert not out.flags[:, RI[wrong]].any()
