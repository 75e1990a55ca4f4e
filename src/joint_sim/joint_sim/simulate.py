"""Offline closed-loop simulation of the joint: plant + sensors + torque controller.

The loop per control period k (t_k = k / rate): sample the true signals and the sensors at t_k,
compute the controller's command from the measured signals, advance the plant (drive, inverter,
BLDC, mechanics) over the period at the PWM rate.  Everything runs in one compiled loop; the same
kernels are what the ROS nodes call one period at a time.  Noise comes from two generators
spawned from the seed (``SeedSequence(seed).spawn(2)``: sensors, drive ADCs), drawn per period.
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from pathlib import Path
import sys
import time
from typing import Protocol

import numba
import numpy as np
from numpy.typing import NDArray
import yaml

from joint_sim.controller import (
    C_LEN, C_TAU_M_DES, COMMAND_NAMES, COMMAND_UNITS, MS_MODE, controller_kernel,
    controller_mode_step, controller_step, new_mode_state,
)
from joint_sim.params import JointParams, ParameterError, dump_params, load_params
from joint_sim.plant.core import (
    N_DRIVE_NOISE, P_LEN, PERIOD_NAMES, PERIOD_UNITS, TR_I1, TR_I2, TR_I3, TR_LEN, TR_Q, TR_TAU_J,
    TR_THETA_M, TR_UDC, TRUE_NAMES, TRUE_UNITS, X_Q, X_TH, advance_period, initial_drive,
    initial_state, no_plant_faults, plant_kernel, true_signals,
)
from joint_sim.sensors import (
    MEAS_NAMES, MEAS_UNITS, N_MEAS, N_TRUE, T_I1, T_I2, T_I3, T_Q, T_TAU_J, T_THETA_M, T_UDC,
    bank_sample, draw_sensor_noise, new_bank_state,
)


class SimulationError(RuntimeError):
    """The simulation diverged (non-finite state) or was asked for something impossible."""


@dataclass(frozen=True)
class SimResult:
    """A run at the sensor rate: arrays of shape (n,) per signal, with names and units."""

    t: NDArray[np.float64]
    true: dict
    measured: dict
    command: dict
    period: dict
    units: dict
    params: JointParams
    #: per sensor topic (short name): 1 where a fresh message reached the controller in that
    #: period (only runs with faults; fault-free runs deliver every message)
    delivered: dict = field(default_factory=dict)
    #: (n, n_sub, 3): the duties of legs a, b, c in each PWM period of each control period (the
    #: DSP's switching states; ``period['duty_*']`` are their means)
    duty_trace: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 0, 3)))
    #: runs with message faults: every sensor message as the receivers got it,
    #: ``(period k delivered, topic, stamp period, values)`` in delivery order
    messages: list = field(default_factory=list)
    #: runs with a supervisor: the controller's mode in each period
    #: (``joint_sim.controller.MODE_*``: normal, tolerant, brake, off); empty otherwise
    mode: NDArray[np.int8] = field(default_factory=lambda: np.zeros(0, dtype=np.int8))

    def save_npz(self, path: str | Path) -> None:
        """Write all signals to one .npz file (keys '<group>/<name>')."""
        arrays = {'t': self.t, 'duty_trace': self.duty_trace}
        for group in ('true', 'measured', 'command', 'period'):
            for name, arr in getattr(self, group).items():
                arrays[f'{group}/{name}'] = arr
        np.savez_compressed(path, **arrays)


def noise_generators(seed: int):
    """The two independent noise streams of a run: (sensors, drive ADCs)."""
    s_sens, s_drive = np.random.SeedSequence(seed).spawn(2)
    return np.random.default_rng(s_sens), np.random.default_rng(s_drive)


def draw_drive_noise(rng: np.random.Generator, n_periods: int, n_sub: int) -> NDArray:
    """Standard normals of the drive ADCs, shape (n_periods, n_sub, 4); row-by-row equal."""
    return rng.standard_normal((n_periods, n_sub, N_DRIVE_NOISE))


@numba.njit(cache=True, error_model='numpy')
def true_to_sensor_input(tr: NDArray[np.float64], out: NDArray[np.float64]) -> None:
    """Pick the sensor-bank inputs (T_* slots) out of the true-signal vector (TR_* slots)."""
    out[T_Q] = tr[TR_Q]
    out[T_THETA_M] = tr[TR_THETA_M]
    out[T_TAU_J] = tr[TR_TAU_J]
    out[T_I1] = tr[TR_I1]
    out[T_I2] = tr[TR_I2]
    out[T_I3] = tr[TR_I3]
    out[T_UDC] = tr[TR_UDC]


class FaultHooks(Protocol):
    """What the closed loop asks a fault layer (``joint_faults.apply.Injector``) per period k.

    ``plant(t)`` -> ``(kernel, health, enabled, pf)``; ``encoders(t)`` -> ``(line_force,
    freeze)``; ``sensors(t, meas, true)`` changes the sensor outputs in place;
    ``controller_view(k, t, meas, view)`` -> per-topic delivered flags, updating ``view`` (the
    measurements as the controller has received them); ``command(k, t, tau)`` -> the torque the
    drive applies.
    """

    def plant(self, t: float): ...
    def encoders(self, t: float): ...
    def sensors(self, t: float, meas: NDArray, true_vec: NDArray) -> None: ...
    def controller_view(self, k: int, t: float, meas: NDArray, view: NDArray) -> dict: ...
    def command(self, k: int, t: float, tau: float) -> float: ...


class SupervisionHooks(Protocol):
    """Fault management in the offline loop (``joint_fdi.evaluation.closed_loop``), per period k.

    ``before(k, t, ms)`` may request a controller mode for period k
    (:func:`joint_sim.controller.request_action` on the mode state ``ms``), from what it
    observed up to period k - 1; ``after(k, t, meas, cmd, per, trace)`` sees what the period
    produced: the measured signals at t_k (after the sensor faults), the command, the drive's
    period outputs and its per-PWM duties (the FDI's inputs of sample k).
    """

    def before(self, k: int, t: float, ms: NDArray) -> None: ...
    def after(self, k: int, t: float, meas: NDArray, cmd: NDArray, per: NDArray,
              trace: NDArray) -> None: ...


@numba.njit(cache=True, error_model='numpy')
def run_loop(x, dstate, sstate, pk, sk, ck, dt_c, sensor_noise, drive_noise, health, enabled,
             pf, tau_in, true_out, meas_out, cmd_out, per_out, trace_out) -> int:
    """Closed loop over ``true_out.shape[0]`` periods; returns the periods completed.

    Stops early (returning the count) if the plant state becomes non-finite.
    """
    n = true_out.shape[0]
    tr = np.empty(TR_LEN)
    tv = np.empty(N_TRUE)
    meas = np.empty(N_MEAS)
    cmd = np.empty(C_LEN)
    per = np.empty(P_LEN)
    line_force = np.full((2, 3), -1, dtype=np.int64)
    freeze = np.zeros(2, dtype=np.int64)
    for k in range(n):
        t = k * dt_c
        true_signals(x, pk, pf, tr)
        true_to_sensor_input(tr, tv)
        bank_sample(sstate, sk, tv, sensor_noise[k], dt_c, line_force, freeze, meas)
        controller_step(ck, t, meas, cmd)
        advance_period(x, dstate, pk, cmd[C_TAU_M_DES], tau_in[k], drive_noise[k], health,
                       enabled, pf, per, trace_out[k])
        true_out[k] = tr
        meas_out[k] = meas
        cmd_out[k] = cmd
        per_out[k] = per
        for j in range(x.shape[0]):
            if not np.isfinite(x[j]):
                return k + 1
    return n


def _faulty_loop(faults: FaultHooks, x, dstate, sstate, pk0, sk, ck, dt_c, sensor_noise,
                 drive_noise, tau_in, true_out, meas_out, cmd_out, per_out, trace_out,
                 delivered, supervisor: SupervisionHooks | None = None,
                 mode_out=None) -> int:
    """The closed loop of :func:`run_loop`, period by period, with the fault layer's hooks.

    With a ``supervisor`` the controller runs in the mode it asks for
    (:func:`joint_sim.controller.controller_mode_step`); ``mode_out[k]`` receives the mode of
    period k.  In the off mode the plant gets no leg enabled (all switches open).
    """
    ms = new_mode_state() if supervisor is not None else None
    off = np.zeros(3, dtype=np.bool_)
    tr = np.empty(TR_LEN)
    tv = np.empty(N_TRUE)
    meas = np.empty(N_MEAS)
    view = np.full(N_MEAS, np.nan)
    cmd = np.empty(C_LEN)
    per = np.empty(P_LEN)
    for k in range(true_out.shape[0]):
        t = k * dt_c
        pk, health, enabled, pf = faults.plant(t)
        true_signals(x, pk, pf, tr)
        true_to_sensor_input(tr, tv)
        line_force, freeze = faults.encoders(t)
        bank_sample(sstate, sk, tv, sensor_noise[k], dt_c, line_force, freeze, meas)
        faults.sensors(t, meas, tr)
        flags = faults.controller_view(k, t, meas, view)
        for name, flag in flags.items():
            delivered.setdefault(name, np.zeros(true_out.shape[0], dtype=np.int8))[k] = flag
        if ms is None:
            controller_step(ck, t, view, cmd)
            drive_on = True
        else:
            supervisor.before(k, t, ms)
            drive_on = controller_mode_step(ck, t, dt_c, view, ms, cmd)
            mode_out[k] = int(ms[MS_MODE])
        tau = faults.command(k, t, cmd[C_TAU_M_DES])
        advance_period(x, dstate, pk, tau, tau_in[k], drive_noise[k], health,
                       enabled if drive_on else off, pf, per, trace_out[k])
        true_out[k] = tr
        meas_out[k] = meas
        cmd_out[k] = cmd
        per_out[k] = per
        if supervisor is not None:
            supervisor.after(k, t, meas, cmd, per, trace_out[k])
        if not np.all(np.isfinite(x)):
            return k + 1
    return true_out.shape[0]


def simulate(params: JointParams, duration_s: float | None = None, q0: float = 0.0,
             tau_ext_nm: NDArray[np.float64] | None = None,
             faults: FaultHooks | None = None,
             supervisor: SupervisionHooks | None = None,
             allow_divergence: bool = False,
             controller_params: JointParams | None = None) -> SimResult:
    """Run the closed loop for ``duration_s`` (default: ``params.sim.duration_s``).

    Parameters
    ----------
    params
        Full parameter set.
    duration_s
        Simulated time in s (> 0).
    q0
        Initial link angle in rad (joint at rest, spring pre-loaded against gravity).
    tau_ext_nm
        Optional external link torque per control period, N m, shape (n_periods,).
    faults
        Optional fault layer (:class:`FaultHooks`, e.g. ``joint_faults.apply.Injector``);
        without it the loop runs fully compiled.
    supervisor
        Optional fault management (:class:`SupervisionHooks`, e.g.
        ``joint_fdi.evaluation.closed_loop``): the controller follows the modes it requests.  Needs
        ``faults`` (an empty schedule reproduces the fault-free run).
    allow_divergence
        Return the periods completed so far (the result is shorter than asked) instead of
        raising when the plant state becomes non-finite.
    controller_params
        The parameter set the controller takes its gains, trajectory and model values (a1,
        m g l) from; None: ``params``.  A plant drawn from a parameter spread
        (:func:`joint_sim.spread.draw_plant`) runs under the controller of the nominal set, as
        a real joint's controller knows only the datasheet.  Its rate must be ``params``'.
    """
    if supervisor is not None and faults is None:
        raise SimulationError('a supervisor needs a fault layer (faults=Injector(params, '
                              'Schedule()) for a fault-free run)')
    dur = params.sim.duration_s if duration_s is None else float(duration_s)
    if not np.isfinite(dur) or dur <= 0:
        raise SimulationError(f'duration_s must be a positive number of seconds, got {dur!r}')
    dt_c = params.dt_control_s
    n = int(round(dur / dt_c))
    pk = plant_kernel(params)
    sk = params.sensors.kernel()
    ck = controller_kernel(params if controller_params is None else controller_params)
    if controller_params is not None and controller_params.dt_control_s != dt_c:
        raise SimulationError('controller_params must have the rate of params '
                              f'({params.controller.rate_hz:g} Hz)')
    x = initial_state(pk, q0)
    dstate = initial_drive(x)
    sstate = new_bank_state(sk, x[X_Q], x[X_TH])
    rng_s, rng_d = noise_generators(params.sim.seed)
    sensor_noise = draw_sensor_noise(rng_s, n)
    drive_noise = draw_drive_noise(rng_d, n, pk.n_sub)
    if tau_ext_nm is None:
        tau_in = np.zeros(n)
    else:
        tau_in = np.asarray(tau_ext_nm, dtype=np.float64)
        if tau_in.shape != (n,) or not np.all(np.isfinite(tau_in)):
            raise SimulationError(f'tau_ext_nm must be {n} finite values (one per period)')
    health = np.zeros(6, dtype=np.int64)
    enabled = np.ones(3, dtype=np.bool_)
    true_out = np.empty((n, TR_LEN))
    meas_out = np.empty((n, N_MEAS))
    cmd_out = np.empty((n, C_LEN))
    per_out = np.empty((n, P_LEN))
    trace_out = np.empty((n, pk.n_sub, 3))
    delivered: dict = {}
    mode_out = np.zeros(n if supervisor is not None else 0, dtype=np.int8)
    if faults is None:
        done = run_loop(x, dstate, sstate, pk, sk, ck, dt_c, sensor_noise, drive_noise, health,
                        enabled, no_plant_faults(), tau_in, true_out, meas_out, cmd_out,
                        per_out, trace_out)
    else:
        done = _faulty_loop(faults, x, dstate, sstate, pk, sk, ck, dt_c, sensor_noise,
                            drive_noise, tau_in, true_out, meas_out, cmd_out, per_out,
                            trace_out, delivered, supervisor, mode_out)
    if done < n:
        if not allow_divergence:
            raise SimulationError(f'plant state became non-finite at t = {done * dt_c:.4f} s')
        n = done
        true_out, meas_out, cmd_out = true_out[:n], meas_out[:n], cmd_out[:n]
        per_out, trace_out = per_out[:n], trace_out[:n]
        mode_out = mode_out[:n]
        delivered = {k: v[:n] for k, v in delivered.items()}
    units = {}
    for names, unit_list in ((TRUE_NAMES, TRUE_UNITS), (MEAS_NAMES, MEAS_UNITS),
                             (COMMAND_NAMES, COMMAND_UNITS), (PERIOD_NAMES, PERIOD_UNITS)):
        units.update({f'{nm}': u for nm, u in zip(names, unit_list)})
    return SimResult(
        t=np.arange(n) * dt_c,
        true={nm: true_out[:, i].copy() for i, nm in enumerate(TRUE_NAMES)},
        measured={nm: meas_out[:, i].copy() for i, nm in enumerate(MEAS_NAMES)},
        command={nm: cmd_out[:, i].copy() for i, nm in enumerate(COMMAND_NAMES)},
        period={nm: per_out[:, i].copy() for i, nm in enumerate(PERIOD_NAMES)},
        units=units, params=params, delivered=delivered, duty_trace=trace_out,
        messages=list(getattr(faults, 'message_log', ()) or ()), mode=mode_out)


def tracking_summary(res: SimResult) -> dict:
    """Tracking error figures of a run (rad and s): RMS, max, and the lag behind q_d."""
    q = res.true['q']
    q_d = res.command['q_d']
    err = q_d - q
    dt = float(res.t[1] - res.t[0]) if res.t.size > 1 else 0.0
    # lag: shift of q that best matches q_d (cross-correlation over +-200 ms)
    best, lag = np.inf, 0
    for s in range(0, min(200, q.size // 2)):
        e = np.mean((q[s:] - q_d[:q.size - s]) ** 2)
        if e < best:
            best, lag = e, s
    return {'rms_error_rad': float(np.sqrt(np.mean(err ** 2))),
            'max_error_rad': float(np.max(np.abs(err))),
            'lag_s': lag * dt,
            'rms_error_after_lag_rad': float(np.sqrt(best))}


def _parse(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog='simulate', description=(
        'Simulate the flexible joint in closed loop and write the thesis Figs. 4.8-4.11 '
        '(positions, velocities, coupling torque, line currents) as PNG files.'))
    ap.add_argument('--params', help='ROS 2 parameter YAML (default: the reference joint)')
    ap.add_argument('--duration', type=float, default=None, help='simulated time in s')
    ap.add_argument('--trajectory', choices=('thesis', 'prototype'), default=None,
                    help='reference trajectory (default: from the parameter file)')
    ap.add_argument('--seed', type=int, default=None, help='noise seed')
    ap.add_argument('--out', default='bags/sim_default', help='output folder')
    ap.add_argument('--no-plots', action='store_true', help='skip the PNG files')
    ap.add_argument('--spread-seed', type=int, default=None, metavar='N',
                    help='draw the plant from the parameter envelope with seed N >= 0 (the '
                         'controller keeps the nominal model; the drawn numbers go to '
                         'spread.yaml); default: the nominal plant')
    ap.add_argument('--envelope', default=None, metavar='FILE',
                    help='parameter envelope YAML for --spread-seed (default: the shipped '
                         'config/parameter_envelope.yaml)')
    return ap.parse_args(argv)


def _plant(params: JointParams, args: argparse.Namespace) -> tuple[JointParams, dict]:
    """The plant of the run: ``params`` or one drawn from the envelope (ParameterError)."""
    from joint_sim.spread import draw_plant, load_envelope
    if args.spread_seed is None:
        if args.envelope is not None:
            raise ParameterError('--envelope needs --spread-seed N (the draw of the plant)')
        return params, {}
    envelope = load_envelope(args.envelope)
    plant, factors = draw_plant(params, envelope, args.spread_seed)
    return plant, {'spread_seed': args.spread_seed, 'envelope': envelope.source,
                   'nominal_params': str(args.params or 'reference joint (joint_params.yaml)'),
                   'drawn': factors}


def main(argv: list[str] | None = None) -> int:
    """Console entry point ``simulate``."""
    args = _parse(argv)
    overrides = {}
    if args.duration is not None:
        overrides['sim.duration_s'] = args.duration
    if args.trajectory is not None:
        overrides['trajectory.kind'] = args.trajectory
    if args.seed is not None:
        overrides['sim.seed'] = args.seed
    try:
        nominal = load_params(args.params, overrides)
        params, spread = _plant(nominal, args)
    except ParameterError as err:
        print(f'simulate: {err}', file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    try:
        res = simulate(params, controller_params=nominal if spread else None)
    except SimulationError as err:
        print(f'simulate: {err}', file=sys.stderr)
        return 1
    wall = time.perf_counter() - t0
    res.save_npz(out / 'run.npz')
    dump_params(params, out / 'params.yaml')
    if spread:
        (out / 'spread.yaml').write_text(yaml.safe_dump(spread, sort_keys=False))
        print(f'plant drawn from {spread["envelope"]} with spread seed {args.spread_seed}: '
              + ', '.join(f'{k} {v:.4g}' for k, v in spread['drawn'].items()))
    summ = tracking_summary(res)
    print(f'simulated {params.sim.duration_s:.3f} s ({params.trajectory.kind} trajectory, '
          f'seed {params.sim.seed}) in {wall:.2f} s wall (incl. compile/cache load)')
    print(f'tracking error q_d - q*: rms {np.degrees(summ["rms_error_rad"]):.4f} deg, '
          f'max {np.degrees(summ["max_error_rad"]):.4f} deg; q* lags q_d by '
          f'{summ["lag_s"] * 1e3:.0f} ms')
    print(f'peak |tau_J*| {np.max(np.abs(res.true["tau_j"])):.2f} N m, peak |i_line*| '
          f'{max(np.max(np.abs(res.true[k])) for k in ("i1", "i2", "i3")):.2f} A')
    if not args.no_plots:
        from joint_sim.plots import write_thesis_figures
        for path in write_thesis_figures(res, out):
            print(f'wrote {path}')
    print(f'wrote {out / "run.npz"} and {out / "params.yaml"}'
          + (f' (the drawn plant; the draw: {out / "spread.yaml"})' if spread else ''))
    return 0


if __name__ == '__main__':
    sys.exit(main())
