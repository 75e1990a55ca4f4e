"""Compare two recordings (e.g. a simulation and the prototype) signal by signal.

Both are interpolated (linearly) onto a common uniform time base over their overlap, with the
coarser of the two sample periods.  Optionally a constant time lag is estimated first: ``lag_s``
is defined by ``proto(t) ~ sim(t - lag_s)`` (positive: the prototype lags), found by normalized
cross-correlation of all common signals within ``+- max_lag_s`` and refined to a fraction of a
sample by maximizing the summed correlation (so offsets and gains do not bias the lag); the
simulation is then evaluated at ``t - lag_s``.  Per signal: RMS error, mean error (bias), max abs
error, Pearson correlation and
normalized RMS (RMS error / RMS of the prototype signal); errors are ``proto - sim``.
"""
from __future__ import annotations

import argparse
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
import math
from pathlib import Path
import sys

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import minimize_scalar
import yaml

from joint_fdi.core.recording import Recording
from joint_fdi.core.signals import GROUP_NAMES, INPUT_GROUP, INPUT_NAMES, INPUT_UNITS
from joint_msgs_py.cli import fail, write_outputs

MIN_SAMPLES = 10


class ComparisonError(ValueError):
    """Two recordings cannot be compared (no overlap, no common signal, too short)."""


@dataclass(frozen=True)
class SignalComparison:
    """Figures of one signal (unit of the signal; ``nrms`` and ``correlation`` are ratios)."""

    name: str
    unit: str
    n_samples: int
    rms_error: float
    mean_error: float
    max_abs_error: float
    correlation: float
    nrms: float
    rms_proto: float
    rms_sim: float


@dataclass
class Comparison:
    """Result of :func:`compare`; the aligned series are kept for :meth:`plot`."""

    signals: dict
    lag_s: float
    t_start_s: float
    t_end_s: float
    sample_period_s: float
    sim_source: str = ''
    proto_source: str = ''
    #: name -> (t, sim, proto) on the common time base (after the lag)
    series: dict = field(default_factory=dict, repr=False)
    #: 'sim' / 'proto' -> the recording's timing (joint_fdi.io.timing.Timing.to_dict)
    timing: dict = field(default_factory=dict)

    def __getitem__(self, name: str) -> SignalComparison:
        """The figures of signal ``name``."""
        return self.signals[name]

    def report(self) -> str:
        """A plain-text table, one row per signal."""
        lines = [(f'comparison sim {self.sim_source!r} vs proto {self.proto_source!r}: '
                  f't = {self.t_start_s:.4f} .. {self.t_end_s:.4f} s, '
                  f'dt {self.sample_period_s:.4g} s, lag (proto behind sim) '
                  f'{self.lag_s * 1e3:.3f} ms'),
                 (f'{"signal":<10} {"unit":<5} {"samples":>8} {"rms err":>11} '
                  f'{"mean err":>11} {"max |err|":>11} {"corr":>9} {"nRMS":>9}')]
        for s in self.signals.values():
            lines.append(f'{s.name:<10} {s.unit:<5} {s.n_samples:>8d} {s.rms_error:>11.4g} '
                         f'{s.mean_error:>11.4g} {s.max_abs_error:>11.4g} '
                         f'{s.correlation:>9.6f} {s.nrms:>9.4g}')
        return '\n'.join(lines)

    def to_dict(self) -> dict:
        """Plain-data form (what :meth:`to_yaml` writes)."""
        return {'sim_source': self.sim_source, 'proto_source': self.proto_source,
                't_start_s': self.t_start_s, 't_end_s': self.t_end_s,
                'sample_period_s': self.sample_period_s, 'lag_s': self.lag_s,
                **({'timing': self.timing} if self.timing else {}),
                'signals': {k: {f: (float(v) if isinstance(v, float) else v)
                                for f, v in asdict(s).items() if f != 'name'}
                            for k, s in self.signals.items()}}

    def to_yaml(self) -> str:
        """YAML text of :meth:`to_dict`."""
        return yaml.safe_dump(self.to_dict(), sort_keys=False)

    def plot(self, out_dir: str | Path) -> list[Path]:
        """One PNG per signal (overlay + error subplot) into ``out_dir``; returns the paths."""
        import matplotlib
        matplotlib.use('Agg')
        import matplotlib.pyplot as plt
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        paths = []
        for name, (t, a, b) in self.series.items():
            s = self.signals[name]
            fig, (ax0, ax1) = plt.subplots(2, 1, sharex=True, figsize=(9, 5.5),
                                           gridspec_kw={'height_ratios': [2, 1]})
            ax0.plot(t, a, label='sim', lw=1.0)
            ax0.plot(t, b, label='proto', lw=1.0, ls='--')
            ax0.set_ylabel(f'{name} ({s.unit})')
            ax0.set_title(f'{name}: rms err {s.rms_error:.3g} {s.unit}, nRMS {s.nrms:.3g}, '
                          f'corr {s.correlation:.4f}, lag {self.lag_s * 1e3:.2f} ms')
            ax0.legend(loc='best')
            ax0.grid(True, alpha=0.3)
            ax1.plot(t, b - a, color='C3', lw=0.8)
            ax1.set_ylabel(f'proto - sim ({s.unit})')
            ax1.set_xlabel('t (s)')
            ax1.grid(True, alpha=0.3)
            fig.tight_layout()
            p = out / f'compare_{name}.png'
            fig.savefig(p, dpi=90)
            plt.close(fig)
            paths.append(p)
        return paths


def _period(t: NDArray[np.float64]) -> float:
    return float(np.median(np.diff(t)))


def _stats(name: str, a: NDArray[np.float64], b: NDArray[np.float64]) -> SignalComparison:
    e = b - a
    rms_p = float(np.sqrt(np.mean(b * b)))
    sa, sb = float(np.std(a)), float(np.std(b))
    corr = (float(np.mean((a - a.mean()) * (b - b.mean())) / (sa * sb))
            if sa > 0.0 and sb > 0.0 else float('nan'))
    if sa > 0.0 and sb > 0.0:
        corr = max(-1.0, min(1.0, corr))
    rms_e = float(np.sqrt(np.mean(e * e)))
    return SignalComparison(name, INPUT_UNITS[INPUT_NAMES.index(name)], int(a.shape[0]), rms_e,
                            float(np.mean(e)), float(np.max(np.abs(e))), corr,
                            rms_e / rms_p if rms_p > 0.0 else float('inf'), rms_p,
                            float(np.sqrt(np.mean(a * a))))


def compare(sim: Recording, proto: Recording, signals: Sequence[str] | None = None,
            max_lag_s: float = 0.05) -> Comparison:
    """Compare ``sim`` with ``proto`` per signal on their common time base.

    Parameters
    ----------
    sim, proto : Recording
        The two recordings (time in s; signals in their INPUT_UNITS).
    signals : sequence of str, optional
        Input names to compare (default: every input present in both).
    max_lag_s : float
        Search a constant lag within ``+- max_lag_s`` (s); 0 disables the search.

    Returns
    -------
    Comparison

    Raises
    ------
    ComparisonError
        No time overlap, no common signal, an unknown or missing signal, or too few samples.
    """
    if not (math.isfinite(max_lag_s) and max_lag_s >= 0.0):
        raise ComparisonError(f'max_lag_s must be >= 0 s, got {max_lag_s}')
    for label, r in (('sim', sim), ('proto', proto)):
        if r.n < MIN_SAMPLES:
            raise ComparisonError(f'{label} recording too short: {r.n} samples '
                                  f'(need {MIN_SAMPLES})')
    names = _signal_names(sim, proto, signals)
    tg, dt = common_time_base(sim.t, proto.t)
    sim_at = _Resampler.of(sim, names, dt)
    proto_at = _Resampler.of(proto, names, dt)
    prot = {nm: proto_at(nm, tg) for nm in names}
    overlap_s = float(min(sim.t[-1], proto.t[-1]) - tg[0])
    lag = _estimate_lag(sim_at, prot, tg, dt, max_lag_s, overlap_s)
    stats, series = {}, {}
    for nm in names:
        a = sim_at(nm, tg - lag)
        b = prot[nm]
        m = np.isfinite(a) & np.isfinite(b)
        if m.sum() < MIN_SAMPLES:
            raise ComparisonError(f'signal {nm!r}: only {int(m.sum())} samples valid in both '
                                  'recordings')
        stats[nm] = _stats(nm, a[m], b[m])
        series[nm] = (tg[m], a[m], b[m])
    return Comparison(stats, lag, float(tg[0]), float(tg[-1]), dt, sim.source, proto.source,
                      series)


def _signal_names(sim: Recording, proto: Recording, signals: Sequence[str] | None) -> list[str]:
    """The inputs to compare: ``signals``, checked against both recordings, or all common."""
    common = [nm for i, nm in enumerate(INPUT_NAMES)
              if GROUP_NAMES[INPUT_GROUP[i]] in sim.groups
              and GROUP_NAMES[INPUT_GROUP[i]] in proto.groups]
    names = common if signals is None else list(signals)
    for nm in names:
        if nm not in INPUT_NAMES:
            raise ComparisonError(f'unknown signal {nm!r} (known: {INPUT_NAMES})')
        if nm not in common:
            raise ComparisonError(f'signal {nm!r} is not in both recordings '
                                  f'(common: {common})')
    if not names:
        raise ComparisonError(f'the recordings share no signal (sim: {sim.groups}, '
                              f'proto: {proto.groups})')
    return names


def common_time_base(t_sim: NDArray[np.float64], t_proto: NDArray[np.float64]
                     ) -> tuple[NDArray[np.float64], float]:
    """The uniform time base (s) over the overlap, with the coarser sample period (s).

    The grid starts at the later start and steps by the larger median sample period; its last
    point is clipped to the earlier end.

    Raises
    ------
    ComparisonError
        The recordings overlap by less than ``MIN_SAMPLES`` periods.
    """
    dt = max(_period(t_sim), _period(t_proto))
    t0 = max(t_sim[0], t_proto[0])
    t1 = min(t_sim[-1], t_proto[-1])
    if t1 - t0 < MIN_SAMPLES * dt:
        raise ComparisonError(f'the recordings overlap only over {max(0.0, t1 - t0):.4g} s '
                              f'(sim {t_sim[0]:.4g} .. {t_sim[-1]:.4g} s, proto '
                              f'{t_proto[0]:.4g} .. {t_proto[-1]:.4g} s)')
    return np.minimum(t0 + dt * np.arange(math.floor((t1 - t0) / dt + 1e-6) + 1), t1), dt


@dataclass(frozen=True)
class _Resampler:
    """Linear interpolation of a recording's signals; NaN next to invalid samples and outside."""

    t: NDArray[np.float64]
    values: dict
    ok: dict
    tol_s: float

    @classmethod
    def of(cls, rec: Recording, names: Sequence[str], dt: float) -> _Resampler:
        values = {nm: rec.signal(nm) for nm in names}
        ok = {nm: np.isfinite(v) for nm, v in values.items()}
        return cls(rec.t, values, ok, 1e-6 * dt)

    def __call__(self, nm: str, tt: NDArray[np.float64]) -> NDArray[np.float64]:
        """Signal ``nm`` at the times ``tt`` (s)."""
        v, ok = self.values[nm], self.ok[nm]
        out = np.interp(tt, self.t, np.where(ok, v, 0.0))
        valid = np.interp(tt, self.t, ok.astype(float)) > 0.999
        inside = (tt >= self.t[0] - self.tol_s) & (tt <= self.t[-1] + self.tol_s)
        return np.where(valid & inside, out, np.nan)


def _correlation(a: NDArray[np.float64], b: NDArray[np.float64]) -> float | None:
    """Pearson correlation over the samples finite in both (0 for a constant one).

    None when fewer than ``MIN_SAMPLES`` samples are finite in both.
    """
    m = np.isfinite(a) & np.isfinite(b)
    if m.sum() < MIN_SAMPLES:
        return None
    x, y = a[m] - a[m].mean(), b[m] - b[m].mean()
    den = math.sqrt(float(x @ x) * float(y @ y))
    return float(x @ y) / den if den > 0.0 else 0.0


def _shifted_correlation(base: dict, prot: dict, k: int) -> float:
    """Summed correlation of every signal with the prototype ``k`` samples behind."""
    tot = 0.0
    for nm, a in base.items():
        b = prot[nm]
        if k >= 0:
            aa, bb = a[:a.shape[0] - k], b[k:]
        else:
            aa, bb = a[-k:], b[:b.shape[0] + k]
        c = _correlation(aa, bb)
        if c is not None:
            tot += c
    return tot


def _estimate_lag(sim_at: _Resampler, prot: dict, tg: NDArray[np.float64], dt: float,
                  max_lag_s: float, overlap_s: float) -> float:
    """``lag_s`` (s) with ``proto(t) ~ sim(t - lag_s)`` within ``+- max_lag_s`` (0: no search).

    The best whole-sample shift by summed correlation, then refined between its neighbours by
    minimizing the summed ``1 - correlation`` (insensitive to offsets and gains between the
    two recordings).
    """
    kmax = math.floor(max_lag_s / dt)
    if kmax <= 0:
        return 0.0
    if 2 * kmax + MIN_SAMPLES > tg.shape[0]:
        raise ComparisonError(f'max_lag_s {max_lag_s} s is too long for the overlap of '
                              f'{overlap_s:.4g} s')
    base = {nm: sim_at(nm, tg) for nm in prot}
    scores = [_shifted_correlation(base, prot, k) for k in range(-kmax, kmax + 1)]
    kbest = int(np.argmax(scores)) - kmax

    def cost(lag_s: float) -> float:
        tot = 0.0
        for nm, b in prot.items():
            c = _correlation(sim_at(nm, tg - lag_s), b)
            tot += 1.0 - (c if c is not None else 0.0)
        return tot

    lag = kbest * dt
    lo, hi = (kbest - 1) * dt, (kbest + 1) * dt
    opt = minimize_scalar(cost, bounds=(max(lo, -max_lag_s), min(hi, max_lag_s)),
                          method='bounded', options={'xatol': dt * 1e-4})
    # the refinement must beat the whole-sample shift by more than rounding noise
    return float(opt.x) if float(opt.fun) < cost(lag) - 1e-9 * len(prot) else lag


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog='compare', description=(
        'Compare a simulated and a prototype recording signal by signal; write '
        'comparison.yaml and one overlay PNG per signal.  Recordings of any rate: CSV logs and '
        'foreign bags are read on their own sample grid (the period estimated over the file).'))
    ap.add_argument('sim_recording', help='rosbag2 bag or CSV log of the simulation')
    ap.add_argument('proto_recording', help='rosbag2 bag or CSV log of the prototype')
    ap.add_argument('--mapping-sim', help='topic/column mapping YAML of the sim recording')
    ap.add_argument('--mapping-proto', help='topic/column mapping YAML of the proto recording')
    ap.add_argument('--params', help='FDI parameter file (the gear ratio of a link-side motor '
                    'angle, the alignment window; default: the shipped one)')
    ap.add_argument('--joint', type=int, help='joint number of a multi-joint log (replaces '
                    '{joint} in the mapping(s) that have it)')
    ap.add_argument('--out', default='comparison', help='output directory (default: %(default)s)')
    ap.add_argument('--signals', nargs='+', help='signals to compare (default: all common)')
    ap.add_argument('--max-lag-s', type=float, default=0.05,
                    help='lag search range (s), 0 = none (default: %(default)s)')
    ap.add_argument('--no-plots', action='store_true', help='skip the PNG files')
    return ap


def _load(path: str, mapping: str | None, params, joint: int | None, label: str):
    """A recording on its own grid, its rate checked against the FDI's range; its timing."""
    from joint_fdi.core.rate import for_period
    from joint_fdi.io.sources import load_mapping, read_source
    m = None
    if mapping is not None:
        m = load_mapping(mapping)
        if not m.templated:
            joint = None
    elif joint is not None:
        joint = None
    data = read_source(Path(path), m, params, joint=joint)
    if data.error is not None:
        raise data.error
    if data.recording.n == 0:
        raise ComparisonError(f'{label} recording {path}: no sample')
    if data.timing is not None:
        for_period(params, data.timing.period_s)          # a rate the FDI can take
    return data.recording, data.timing


def _read_inputs(args: argparse.Namespace) -> tuple[Recording, Recording, dict]:
    """Both recordings (checked first to exist) and the timing of each."""
    from joint_fdi.core.params import load_fdi_params
    from joint_fdi.io.sources import load_mapping
    for label, p in (('sim recording', args.sim_recording),
                     ('proto recording', args.proto_recording),
                     ('sim mapping', args.mapping_sim),
                     ('proto mapping', args.mapping_proto),
                     ('FDI parameter file', args.params)):
        if p is not None and not Path(p).exists():
            raise ComparisonError(f'{label} {p} does not exist')
    if args.joint is not None and not any(
            m is not None and load_mapping(m).templated
            for m in (args.mapping_sim, args.mapping_proto)):
        raise ComparisonError(f'--joint {args.joint}: neither mapping has a {{joint}} '
                              'placeholder')
    params = load_fdi_params(args.params)
    sim, t_sim = _load(args.sim_recording, args.mapping_sim, params, args.joint, 'sim')
    proto, t_proto = _load(args.proto_recording, args.mapping_proto, params, args.joint,
                           'proto')
    return sim, proto, {k: t for k, t in (('sim', t_sim), ('proto', t_proto)) if t is not None}


def main(argv: Sequence[str] | None = None) -> int:
    """Command line ``compare <sim> <proto> [--mapping-sim] [--mapping-proto] [--out dir]``.

    Returns 0 on success, 2 on bad input (message on stderr, nothing written).
    """
    args = _parser().parse_args(argv)
    try:
        sim, proto, timing = _read_inputs(args)
        result = compare(sim, proto, signals=args.signals, max_lag_s=args.max_lag_s)
    except (ValueError, OSError, ImportError, RuntimeError) as err:
        return fail('compare', err)
    result.timing = {k: t.to_dict() for k, t in timing.items()}
    for k, t in timing.items():
        print(f'{k}: {t.report()}')
    print(result.report())
    out = Path(args.out)
    paths: list = []

    def write() -> None:
        out.mkdir(parents=True, exist_ok=True)
        (out / 'comparison.yaml').write_text(result.to_yaml())
        paths.extend([] if args.no_plots else result.plot(out))

    code = write_outputs('compare', out, write, done='')
    if code == 0:
        print(f'wrote {out / "comparison.yaml"} and {len(paths)} plots')
    return code


if __name__ == '__main__':
    sys.exit(main())
