"""Zero false alarms: the shipped thresholds on fault-free runs that calibration never saw.

Thesis 5.1: the thresholds aim at "zero false positive detection".  The shipped file was
calibrated on seeds 0-4 (``calibrated_from``); here seeds 10-12 -- other sensor and drive noise
-- on both trajectories, every signal (chapter 5) and the prototype's signals (chapter 6), and a
load between the calibrated ones, must raise no flag at all and leave the verdict empty.
"""
from __future__ import annotations

import re

import numpy as np
import pytest

from joint_fdi.core.detector import FdiCore
from joint_fdi.core.params import load_fdi_params
from joint_fdi.core.signals import RESIDUAL_INDEX, RESIDUAL_NAMES, RESIDUALS
from joint_fdi.core.thresholds import Thresholds
from joint_fdi.evaluation.calibration import VARIANTS
from joint_fdi.evaluation.simulated_runs import recording_from_sim
from joint_sim.params import load_params
from joint_sim.simulate import simulate

HELD_OUT = (10, 11, 12)
DURATION_S = 8.0


@pytest.fixture(scope='module')
def shipped() -> Thresholds:
    return Thresholds.load()


def test_shipped_thresholds_come_from_other_seeds(shipped) -> None:
    seeds = {int(m.group(1)) for s in shipped.sources for m in [re.search(r'seed=(\d+)', s)]
             if m}
    assert seeds and not seeds & set(HELD_OUT)
    assert shipped.margin == 1.5
    assert any(s.startswith('command: fdi_calibrate') for s in shipped.sources)
    assert {'thesis', 'prototype'} <= {s.split(':')[1] for s in shipped.sources
                                       if s.startswith('sim:')}


@pytest.mark.parametrize('trajectory', ('thesis', 'prototype'))
@pytest.mark.parametrize('seed, load_nm', [(10, 0.0), (11, 0.0), (12, 2.5)])
def test_no_false_alarm_on_held_out_runs(shipped, trajectory, seed, load_nm) -> None:
    p = load_params(overrides={'trajectory.kind': trajectory, 'sim.seed': seed,
                               'mechanics.load_torque_nm': load_nm})
    assert p.sensors.torque.analog.noise_std > 0 and p.sensors.current.noise_std > 0
    res = simulate(p, DURATION_S)
    fp = load_fdi_params()
    warm = int(round(fp.processing.warmup_s / fp.processing.sample_period_s))
    for variant, inputs in VARIANTS.items():
        rec = recording_from_sim(res, inputs=inputs)
        core = FdiCore(fp, shipped, rec.groups)
        out = core.run_recording(rec)
        enabled = [RESIDUAL_INDEX[n] for n in core.availability.enabled]
        # the residuals really were evaluated after the warm-up (a test that can fail); the
        # direct quotients est_k / est_n are NaN where the deflection is exactly zero
        # (the order spectra need 8 motor revolutions of travel for their first window)
        share = np.mean(np.isfinite(out.residuals[warm + 5:, enabled]), axis=0)
        spectral = np.array([RESIDUALS[i].method == 'signal' for i in enabled])
        assert np.all(share[~spectral] > 0.99) and np.all(share[spectral] > 0.5), variant
        # against the thresholds applied (the dynamic ones are below the fixed ones)
        worst = np.nanmax(np.abs(out.residuals[:, enabled]) / out.applied[:, enabled], axis=0)
        flagged = [RESIDUAL_NAMES[enabled[i]] for i in np.flatnonzero(worst > 1.0)]
        assert not flagged, f'{variant}: false alarm on {flagged} (|r|/threshold ' \
                            f'{np.round(worst[worst > 1.0], 3)})'
        assert not out.flags.any(), variant
        assert set(out.verdict) == {''}, variant
