"""Figures of a simulated run in the style of thesis Figs. 4.8-4.11 (matplotlib, Agg backend)."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def write_thesis_figures(res, out_dir: str | Path) -> list[Path]:
    """Write positions, velocities, coupling torque and line currents as PNG; return the paths.

    ``res`` is a :class:`joint_sim.simulate.SimResult`.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t = res.t
    n = res.params.mechanics.gear_ratio
    tr, me, cm = res.true, res.measured, res.command
    paths = []

    def save(fig, name):
        p = out / name
        fig.tight_layout()
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)

    fig, ax = plt.subplots(figsize=(8, 4.5))
    ax.plot(t, np.degrees(cm['q_d']), 'k--', lw=1.2, label='$q_{id}$ (reference)')
    ax.plot(t, np.degrees(tr['q']), lw=1.2, label='$q^*$ (link)')
    ax.plot(t, np.degrees(tr['theta_m'] / n), lw=1.0, label=r'$\theta_m^*/N$ (motor)')
    ax.plot(t, np.degrees(me['q']), lw=0.6, alpha=0.7, label='$q$ (measured)')
    ax.set(xlabel='t (s)', ylabel='position (deg)',
           title='Motor- and link-side position vs reference (cf. thesis Fig. 4.8)')
    ax.grid(True, alpha=0.3)
    ax.legend(loc='upper right', fontsize=8)
    save(fig, 'fig_4_8_positions.png')

    fig, ax = plt.subplots(figsize=(8, 4.5))
    ax.plot(t, tr['dq'], lw=1.2, label=r'$\dot q^*$ (link)')
    ax.plot(t, tr['dtheta_m'] / n, lw=1.0, label=r'$\dot\theta_m^*/N$ (motor)')
    ax.plot(t, me['dq'], lw=0.5, alpha=0.6, label=r'$\dot q$ (measured)')
    ax.plot(t, cm['dq_d'], 'k--', lw=1.0, label=r'$\dot q_{id}$')
    ax.set(xlabel='t (s)', ylabel='velocity (rad/s)',
           title='Motor- and link-side velocity (cf. thesis Fig. 4.9)')
    ax.grid(True, alpha=0.3)
    ax.legend(loc='upper right', fontsize=8)
    save(fig, 'fig_4_9_velocities.png')

    fig, ax = plt.subplots(figsize=(8, 4.5))
    ax.plot(t, me['tau_j'], lw=0.5, alpha=0.7, label=r'$\tau_J$ (measured)')
    ax.plot(t, tr['tau_j'], lw=1.2, label=r'$\tau_J^*$')
    ax.plot(t, tr['tau_g'], 'k:', lw=1.0, label=r'$\tau_g$ (gravity)')
    ax.set(xlabel='t (s)', ylabel='torque (N m)', title='Coupling torque (cf. thesis Fig. 4.10)')
    ax.grid(True, alpha=0.3)
    ax.legend(loc='upper right', fontsize=8)
    save(fig, 'fig_4_10_coupling_torque.png')

    fig, ax = plt.subplots(figsize=(8, 4.5))
    for k in ('i1', 'i2', 'i3'):
        ax.plot(t, tr[k], lw=0.9, label=f'${k[0]}_{k[1]}^*$')
    ax.set(xlabel='t (s)', ylabel='current (A)', title='Line currents (cf. thesis Fig. 4.11)')
    ax.grid(True, alpha=0.3)
    ax.legend(loc='upper right', fontsize=8)
    save(fig, 'fig_4_11_line_currents.png')
    return paths
