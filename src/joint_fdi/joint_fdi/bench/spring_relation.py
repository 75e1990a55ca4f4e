"""What the spring relation's fault-free error is made of: the figures for a finer q^.

``python -m joint_fdi.bench.spring_relation`` simulates the reference joint fault-free (the
nominal plant, every signal) and prints, per trajectory and seed, the largest and the RMS
``obs_q`` (q^ - q, rad) after the warm-up -- as the FDI computes it, and corrected afterwards
for the two effects its model leaves out:

- **the spring's hysteresis** (thesis eq. 4.12, ``d tau_h = -alpha |dD| tau_h + A dD``) with
  the reference joint's ``alpha`` and ``A`` (joint_sim's parameters), the deflection rate
  taken from the torque reading, ``dD = d tau_J / K`` (its model-filtered derivative: an
  offset of the reading does not move it): ``q^ = theta_m/N - D(tau_J - tau_h)``, i.e.
  ``obs_q + tau_h / K`` to first order;
- **the link encoder's edge count**: an incremental encoder reports the edges it passed, so
  its reading is on average half a count below the position (``--link-cpr``, 36 000 counts
  per revolution on the reference joint: 8.7e-5 rad, 2.6 N m of spring torque).

obs_q's threshold is 1.5 x its fault-free maximum over the calibration (plus the tolerance
terms), so the maximum is the figure that says how much finer the relation would get.
Prints figures; asserts nothing (benchmarks are scripts, not tests).
"""
from __future__ import annotations

import argparse
import math
import sys

import numpy as np


def spring_errors(trajectory: str, seed: int, duration_s: float, link_cpr: float) -> dict:
    """obs_q's fault-free (max, rms) as computed and with each correction, one run."""
    from joint_fdi.core.detector import FdiCore
    from joint_fdi.core.signals import INPUT_NAMES, RESIDUAL_INDEX
    from joint_fdi.evaluation.campaign.scenarios import VARIANTS
    from joint_fdi.evaluation.campaign.worker import _fdi_setup, _sim_params
    from joint_fdi.evaluation.simulated_runs import recording_from_sim, simulate_plant

    fp, th = _fdi_setup()
    p = _sim_params(trajectory, seed, 0.0)
    res, _ = simulate_plant(p, 'nominal', duration_s, None)
    me = p.mechanics
    rec = recording_from_sim(res, inputs=VARIANTS['full'])
    out = FdiCore(fp, th, rec.groups).run_recording(rec)
    r = out.residuals[:, RESIDUAL_INDEX['obs_q']]
    tau = rec.u[:, INPUT_NAMES.index('tau_j')]
    dt = float(np.median(np.diff(out.t)))
    k = fp.model.stiffness_nm_per_rad
    # the torque reading's rate through a 2nd-order low-pass at the model filter's cutoff
    w = 2.0 * math.pi * fp.processing.model_filter_hz
    x, v, tau_h = 0.0, 0.0, 0.0
    h = np.zeros(tau.size)
    for j in range(tau.size):
        if math.isfinite(tau[j]):
            acc = w * w * (tau[j] - x) - math.sqrt(2.0) * w * v
            v += acc * dt
            x += v * dt
        dd = v / k * dt
        tau_h += -me.hysteresis_alpha_per_rad * abs(dd) * tau_h + me.hysteresis_a_nm_per_rad * dd
        h[j] = tau_h
    half = math.pi / link_cpr
    ok = np.isfinite(r) & (out.t > fp.processing.warmup_s + 0.5)
    cases = {'as computed': r, 'with hysteresis': r + h / k, 'with mid-count': r - half,
             'with both': r + h / k - half}
    return {name: (float(np.max(np.abs(c[ok]))), float(np.sqrt(np.mean(c[ok] ** 2))))
            for name, c in cases.items()}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog='python -m joint_fdi.bench.spring_relation',
                                 description=__doc__.split('\n\n')[0])
    ap.add_argument('--trajectories', default='thesis,prototype')
    ap.add_argument('--seeds', type=int, default=3, help='seeds 0 .. N-1 per trajectory')
    ap.add_argument('--duration-s', type=float, default=8.0)
    ap.add_argument('--link-cpr', type=float, default=36000.0,
                    help='link encoder counts per revolution')
    a = ap.parse_args(argv)
    if a.seeds < 1 or not a.duration_s > 1.0 or not a.link_cpr > 0.0:
        print('spring_relation: --seeds >= 1, --duration-s > 1 and --link-cpr > 0 please',
              file=sys.stderr)
        return 2
    names = ('as computed', 'with hysteresis', 'with mid-count', 'with both')
    print('obs_q fault-free, max / rms (rad):')
    print(f'{"run":16s}' + ''.join(f'{n:>24s}' for n in names))
    for traj in a.trajectories.split(','):
        for seed in range(a.seeds):
            try:
                e = spring_errors(traj, seed, a.duration_s, a.link_cpr)
            except (ValueError, KeyError) as err:
                print(f'spring_relation: {traj}: {err}', file=sys.stderr)
                return 2
            print(f'{traj + " " + str(seed):16s}' + ''.join(
                f'{e[n][0]:>13.3e} / {e[n][1]:.2e}' for n in names))
    return 0


if __name__ == '__main__':
    sys.exit(main())
