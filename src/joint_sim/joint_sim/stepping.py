"""The plant node's stepping: when a control period is advanced, with which command, and how.

No rclpy and no clock.  The plant node (:mod:`joint_sim.nodes.plant_node`) runs one of two
schedules (:func:`make_schedule`); both hand it :class:`Period` records, each "advance period
``k`` with ``tau_nm``, then publish the sample ``next_sample``", which the node carries out on a
:class:`PlantStepper`.  Wall times are passed in (seconds of a monotonic clock), so the tests of
the schedules are hand-computed timelines.

- :class:`Lockstep`: period ``k`` is advanced when the command stamped ``t_k = k period`` arrives,
  or -- a deadline miss -- with the last command held when none arrived within ``timeout_s``
  of the sample's publication.  A run is deterministic.
- :class:`Realtime`: tick ``k`` is due at ``t0 + k period``; it advances period ``k - 1`` with
  the command stamped ``t_{k-1}`` from the :class:`CommandBuffer`, or -- a deadline miss -- with
  the newest older command (zero-order hold).  A tick later than half a period counts as late.

:class:`PlantStepper` is the plant core period by period with its fault layers, exactly as the
offline loop of :func:`joint_sim.simulate.simulate` steps it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from joint_sim.faults import CommandFaults, PlantFaults, PlantPeriodFaults
from joint_sim.params import JointParams
from joint_sim.plant.core import (
    P_LEN, TR_LEN, advance_period, initial_drive, initial_state, no_plant_faults, plant_kernel,
    true_signals,
)
from joint_sim.simulate import draw_drive_noise, noise_generators

MODES = ('lockstep', 'realtime')


class SteppingError(ValueError):
    """A schedule cannot be built as asked (non-positive period, negative duration)."""


@dataclass(frozen=True)
class Period:
    """One control period to carry out.

    Attributes
    ----------
    k : int
        The period advanced (its command is the one stamped ``k * period_ns``).
    tau_nm : float
        The desired motor torque applied in it [N m].
    missed : bool
        Its own command had not arrived: ``tau_nm`` is the held one (a deadline miss).
    next_sample : int or None
        The sample to publish after the advance (``k + 1``); None when the run ends with it.
    """

    k: int
    tau_nm: float
    missed: bool
    next_sample: int | None


class CommandBuffer:
    """The commands received in real time, by stamp, with zero-order hold.

    :meth:`take` returns the command of a period and forgets every older one; when that command
    has not arrived it returns the newest older one, or else the last one taken (``held_nm``,
    0.0 before the first).
    """

    def __init__(self) -> None:
        self._by_stamp: dict[int, float] = {}
        self.held_nm = 0.0

    def __len__(self) -> int:
        return len(self._by_stamp)

    def put(self, stamp_ns: int, tau_nm: float) -> None:
        """Store the command stamped ``stamp_ns`` (a later one with the same stamp replaces it)."""
        self._by_stamp[stamp_ns] = tau_nm

    def take(self, due_ns: int) -> tuple[float, bool]:
        """``(tau_nm, missed)`` for the period stamped ``due_ns``; older commands are dropped."""
        tau = self._by_stamp.pop(due_ns, None)
        missed = tau is None
        older = [t for t in self._by_stamp if t < due_ns]
        if missed and older:
            self.held_nm = self._by_stamp[max(older)]
        elif not missed:
            self.held_nm = tau
        for t in older:
            del self._by_stamp[t]
        return self.held_nm, missed


class _Schedule:
    """What both schedules count: periods done, deadline misses, late ticks; start and stop."""

    def __init__(self, period_ns: int, n_periods: int) -> None:
        if period_ns <= 0:
            raise SteppingError(f'period must be > 0 ns, got {period_ns}')
        if n_periods < 0:
            raise SteppingError(f'number of periods must be >= 0, got {n_periods}')
        self.period_ns = period_ns
        self.n_periods = n_periods
        self.k = 0                      # periods done (= the period to advance next)
        self.misses = 0                 # periods advanced with a held command
        self.late_ticks = 0             # wall-clock ticks later than half a period
        self.max_lateness_s = 0.0
        self.stopped = False
        self._start_s = 0.0

    @property
    def done(self) -> bool:
        """Every period has been advanced, or the run was stopped."""
        return self.stopped or self.k >= self.n_periods

    def start(self, now_s: float) -> int | None:
        """Start at wall time ``now_s``; return the first sample to publish (None: no period)."""
        self._start_s = now_s
        return None if self.done else 0

    def stop(self) -> None:
        """End the run now: no further period."""
        self.stopped = True


class Lockstep(_Schedule):
    """Advance each period on its own command; hold the last one after ``timeout_s`` of wait.

    Parameters
    ----------
    period_ns : int
        The control period [ns].
    n_periods : int
        Periods in the run.
    timeout_s : float
        Wall time to wait for a command before holding the last one [s].
    """

    def __init__(self, period_ns: int, n_periods: int, timeout_s: float) -> None:
        super().__init__(period_ns, n_periods)
        if not timeout_s > 0.0:
            raise SteppingError(f'command timeout must be > 0 s, got {timeout_s!r}')
        self.timeout_s = timeout_s
        self.held_nm = 0.0              # the last command applied [N m]

    def on_command(self, stamp_ns: int, tau_nm: float, now_s: float) -> Period | None:
        """The period a command stamped ``stamp_ns`` releases (None: not the awaited one)."""
        if self.done or stamp_ns != self.k * self.period_ns:
            return None
        return self._advance(tau_nm, False, now_s)

    def sample_sent(self, now_s: float) -> None:
        """The sample that the awaited command answers went out at ``now_s``: wait from then.

        (A plant paced by a slower reader sends it later than the period's advance.)
        """
        self._start_s = now_s

    def on_watchdog(self, now_s: float) -> Period | None:
        """The period released by a deadline miss at ``now_s`` (None: still within the wait)."""
        if self.done or now_s - self._start_s <= self.timeout_s:
            return None
        self.misses += 1
        return self._advance(self.held_nm, True, now_s)

    def _advance(self, tau_nm: float, missed: bool, now_s: float) -> Period:
        k = self.k
        self.k += 1
        self.held_nm = tau_nm
        self._start_s = now_s           # the wait for the next command starts now
        return Period(k, tau_nm, missed, self.k if self.k < self.n_periods else None)


class Realtime(_Schedule):
    """Advance the periods on a wall-clock timeline with the commands that arrived in time.

    Parameters
    ----------
    period_ns : int
        The control period [ns]; tick ``k`` is due at ``t0 + k period``.
    n_periods : int
        Periods in the run (ticks 1 .. n_periods).
    """

    def __init__(self, period_ns: int, n_periods: int) -> None:
        super().__init__(period_ns, n_periods)
        self.commands = CommandBuffer()

    def put(self, stamp_ns: int, tau_nm: float) -> None:
        """A command stamped ``stamp_ns`` has arrived."""
        self.commands.put(stamp_ns, tau_nm)

    def next_due_s(self) -> float:
        """The wall time [s] at which the next tick is due (``t0 + (k + 1) period``)."""
        return self._start_s + (self.k + 1) * self.period_ns * 1e-9

    @property
    def start_s(self) -> float:
        """The wall time [s] of tick 0 (sample 0 goes out then)."""
        return self._start_s

    def next_period(self, now_s: float) -> Period | None:
        """The next period due at wall time ``now_s`` (None: none is due yet, or the run ended).

        Call it until it returns None: a timer that fired late has several ticks due.
        """
        if self.done:
            return None
        tick = self.k + 1
        period_s = self.period_ns * 1e-9
        late_s = now_s - (self._start_s + tick * period_s)
        if late_s < 0.0:
            return None
        if late_s > 0.5 * period_s:
            self.late_ticks += 1
        self.max_lateness_s = max(self.max_lateness_s, late_s)
        tau, missed = self.commands.take(self.k * self.period_ns)
        self.misses += missed
        self.k = tick
        return Period(tick - 1, tau, missed, tick if tick < self.n_periods else None)


def make_schedule(mode: str, rate_hz: float, duration_s: float,
                  timeout_s: float) -> Lockstep | Realtime:
    """The schedule of ``mode`` for a run of ``duration_s`` [s] at ``rate_hz`` [Hz].

    ``timeout_s`` [s] is the lock-step wait for a command (checked in both modes).  The rate
    must divide 1 s into whole ns, so that every stamp ``k * period_ns`` is exact.
    """
    if mode not in MODES:
        raise SteppingError(f"mode must be 'lockstep' or 'realtime', got {mode!r}")
    if not duration_s >= 0:
        raise SteppingError(f'duration_s must be >= 0 s, got {duration_s!r}')
    if not timeout_s > 0:
        raise SteppingError(f'command_timeout_s must be > 0 s, got {timeout_s!r}')
    if not rate_hz >= 1 or rate_hz != round(rate_hz) or (10 ** 9) % round(rate_hz):
        raise SteppingError('controller.rate_hz must be an integer dividing 1e9 (exact ns '
                            'stamps)')
    period_ns = 10 ** 9 // round(rate_hz)
    n_periods = int(round(duration_s / (1.0 / rate_hz)))
    if mode == 'realtime':
        return Realtime(period_ns, n_periods)
    return Lockstep(period_ns, n_periods, timeout_s)


class PlantStepper:
    """The plant core (inverter, motor, drive, mechanics) one control period at a time.

    With the same parameters, seed and commands it gives the true signals of the offline loop
    bit for bit: the drive noise is drawn period by period from the same stream.  The fault
    layers (``plant_faults``, ``command_faults``) follow the schedule they are given.

    Parameters
    ----------
    params : JointParams
        The joint (plant, drive, controller rate, seed).
    """

    def __init__(self, params: JointParams) -> None:
        self.params = params
        self.kernel = plant_kernel(params)
        self.x = initial_state(self.kernel)
        self.dstate = initial_drive(self.x)
        _, self._rng = noise_generators(params.sim.seed)
        self.true = np.empty(TR_LEN)                    # true signals of the last sample
        self.period = np.empty(P_LEN)                   # drive state of the last period
        self.trace = np.empty((self.kernel.n_sub, 3))   # its duty per PWM period
        self.plant_faults = PlantFaults(params, kernel=self.kernel)
        self.command_faults = CommandFaults(params.dt_control_s)
        self.faults_now: PlantPeriodFaults = self.plant_faults.at(0.0)
        #: a safe stop ends with the inverter off (all six switches open), latched
        self.drive_off = False
        self._legs_off = np.zeros(3, dtype=np.bool_)
        # load the compiled kernels now (on copies), not in the first period of the run
        advance_period(self.x.copy(), self.dstate.copy(), self.kernel, 0.0, 0.0,
                       np.zeros((self.kernel.n_sub, 4)), np.zeros(6, dtype=np.int64),
                       np.ones(3, dtype=np.bool_), no_plant_faults(), self.period, self.trace)
        true_signals(self.x, self.kernel, no_plant_faults(), self.true)

    def sample(self, k: int) -> NDArray[np.float64]:
        """The true signals at ``t_k`` (with the plant faults of period ``k``, kept for it)."""
        self.faults_now = f = self.plant_faults.at(k * self.params.dt_control_s)
        true_signals(self.x, f.kernel, f.pf, self.true)
        return self.true

    def advance(self, k: int, tau_nm: float) -> bool:
        """Advance period ``k`` with the command ``tau_nm`` [N m]; False if the state diverged.

        Call :meth:`sample` of period ``k`` first: its faults act in the period.
        """
        noise = draw_drive_noise(self._rng, 1, self.kernel.n_sub)[0]
        applied = self.command_faults.apply(k, k * self.params.dt_control_s, tau_nm)
        f = self.faults_now
        legs = self._legs_off if self.drive_off else f.enabled
        advance_period(self.x, self.dstate, f.kernel, applied, 0.0, noise, f.health, legs, f.pf,
                       self.period, self.trace)
        return bool(np.all(np.isfinite(self.x)))
