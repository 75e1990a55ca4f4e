"""A commissioned FDI on a simulated joint: drifts after commissioning, honest identification.

The joint is commissioned on 8 s of a fault-free run; the FDI then watches runs of the same
joint with another noise seed in which something drifted as it does while a joint works (a
warm magnet, a sagging battery bus, warm grease).  With the drifting tolerances kept
(``fdi_commission``'s default) none of them flags; without them the bus sag does, so the
check can fail.  (Warm grease, friction x0.7, still flags ``obs_tau_ext`` here: the thesis
trajectory does not identify the gear's damping, whose estimate then carries the motor's
friction into tau_ext^ -- the motor-side regression is reported as not identified.)
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest

from joint_fdi.core.detector import FdiCore
from joint_fdi.core.params import load_fdi_params
from joint_fdi.core.signals import RESIDUAL_NAMES
from joint_fdi.evaluation.simulated_runs import recording_from_sim
from joint_fdi.offline.commissioning import commission
from joint_sim.params import load_params
from joint_sim.simulate import simulate

DURATION_S = 8.0
NOMINAL = load_params(overrides={'sim.seed': 11})


@lru_cache(maxsize=2)
def _commissioned(tolerances):
    rec = recording_from_sim(simulate(NOMINAL, DURATION_S))
    return commission([rec], load_fdi_params(), link_side=False, tolerances=tolerances)


def _flagged(comm, overrides: dict) -> list[str]:
    p = load_params(overrides={'sim.seed': 12, **overrides})
    rec = recording_from_sim(simulate(p, DURATION_S, controller_params=NOMINAL))
    out = FdiCore(comm.params, comm.thresholds, rec.groups, disabled=comm.disabled
                  ).run_recording(rec)
    return [RESIDUAL_NAMES[i] for i in np.flatnonzero(out.flags.any(axis=0))]


M = NOMINAL.motor
DRIFTS = {
    'fresh run': {},
    'warm magnet -4 %': {'motor.bemf_constant_vs_per_rad': 0.96 * M.bemf_constant_vs_per_rad},
    'bus sagged to 44 V': {'inverter.bus_voltage_v': 44.0},
}


@pytest.mark.parametrize('name', list(DRIFTS))
def test_drifts_after_commissioning_do_not_flag(name):
    comm = _commissioned('declared')
    assert comm.tolerances is not None and 'bus_voltage' in comm.tolerances.names
    assert _flagged(comm, DRIFTS[name]) == []


def test_without_the_drifting_tolerances_a_bus_sag_flags():
    assert 'lim_u_dc' in _flagged(_commissioned(None), DRIFTS['bus sagged to 44 V'])


def test_a_torque_constant_the_motion_does_not_pin_down_is_not_identified():
    """On the thesis trajectory the joint torque is mostly the link's inertia, and the motor's
    current mostly its friction: tau_J on i_q and i_q on tau_J bracket k_m widely, so the
    commissioning reports it (and the motor-side regression) as not identified and disables
    the motor-side residuals instead of running them on a wrong k_m."""
    comm = _commissioned('declared')
    est = comm.model.estimates
    # the plant's torque constant at the link (the FDI's nominal model holds it: 1.5 x the
    # BEMF constant of the delta winding, times the gear ratio)
    true_km = load_fdi_params().model.torque_constant_nm_per_a * NOMINAL.mechanics.gear_ratio
    assert not est['k_m'].identifiable and 'bracket' in est['k_m'].note
    assert not est['d'].identifiable and not est['B_m'].identifiable
    assert {'obs_tau_m', 'par_none', 'obs_tau_d'} <= set(comm.disabled)
    lo, hi = est['k_m'].ci95
    assert lo <= true_km <= hi, (est['k_m'], true_km)


def test_the_link_bearing_friction_is_commissioned_only_where_identified_and_physical():
    """The link-side regression's Coulomb friction goes into the model (the plant's LuGre
    bearing: Coulomb 1.0 N m, stiction 1.3 N m); its viscous term comes out negative (the
    Stribeck drop a viscous line cannot follow) and is left out (0), never the datasheet's."""
    comm = _commissioned('declared')
    est, m = comm.model.estimates, comm.params.model
    assert est['F_cl'].identifiable and 0.9 < est['F_cl'].value < 1.5
    assert m.link_coulomb_friction_nm == est['F_cl'].value
    assert est['F_vl'].value < 0.0 and m.link_viscous_friction_nms_per_rad == 0.0
    assert 'link_coulomb_friction_nm' not in comm.model.placeholders


def test_estimates_and_damping_torque_get_fixed_thresholds_and_no_change_tests():
    """The RLS estimates (an average over their memory) and the damping torque (the spring's
    deflection rate, ringing at a stop while the operating point is near 0) run on a fixed
    commissioned threshold, not an operating-point envelope; the change tests of est_n_rls
    are not commissioned."""
    from joint_fdi.core.signals import RESIDUAL_INDEX
    from joint_fdi.offline.commissioning import NO_ENVELOPE, NOT_COMMISSIONED
    comm = _commissioned('declared')
    running = [n for n in NO_ENVELOPE if n not in comm.disabled]
    assert running, comm.disabled
    for name in running:
        i = RESIDUAL_INDEX[name]
        assert np.isinf(comm.thresholds.dyn_base[i])
        assert np.isfinite(comm.thresholds.values[i]) and comm.thresholds.values[i] > 0.0
    for name in NOT_COMMISSIONED:
        assert name in comm.disabled
