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
import math
import sys
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import yaml
from numpy.typing import NDArray
from scipy.optimize import minimize_scalar

from joint_fdi.recording import Recording
from joint_fdi.signals import GROUP_NAMES, INPUT_GROUP, INPUT_NAMES, INPUT_UNITS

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
    common = [nm for i, nm in enumerate(INPUT_NAMES)
              if GROUP_NAMES[INPUT_GROUP[i]] in sim.groups
              and GROUP_NAMES[INPUT_GROUP[i]] in proto.groups]
    if signals is None:
        names = common
    else:
        names = list(signals)
        for nm in names:
            if nm not in INPUT_NAMES:
                raise ComparisonError(f'unknown signal {nm!r} (known: {INPUT_NAMES})')
            if nm not in common:
                raise ComparisonError(f'signal {nm!r} is not in both recordings '
                                      f'(common: {common})')
    if not names:
        raise ComparisonError(f'the recordings share no signal (sim: {sim.groups}, '
                              f'proto: {proto.groups})')
    dt = max(_period(sim.t), _period(proto.t))
    t0 = max(sim.t[0], proto.t[0])
    t1 = min(sim.t[-1], proto.t[-1])
    if t1 - t0 < MIN_SAMPLES * dt:
        raise ComparisonError(f'the recordings overlap only over {max(0.0, t1 - t0):.4g} s '
                              f'(sim {sim.t[0]:.4g} .. {sim.t[-1]:.4g} s, proto '
                              f'{proto.t[0]:.4g} .. {proto.t[-1]:.4g} s)')
    raw_s = {nm: sim.signal(nm) for nm in names}
    raw_p = {nm: proto.signal(nm) for nm in names}
    ok_s = {nm: np.isfinite(v) for nm, v in raw_s.items()}

    def sim_at(nm: str, tt: NDArray[np.float64]) -> NDArray[np.float64]:
        v, ok = raw_s[nm], ok_s[nm]
        out = np.interp(tt, sim.t, np.where(ok, v, 0.0))
        valid = np.interp(tt, sim.t, ok.astype(float)) > 0.999
        tol = 1e-6 * dt
        return np.where(valid & (tt >= sim.t[0] - tol) & (tt <= sim.t[-1] + tol), out, np.nan)

    tg = np.minimum(t0 + dt * np.arange(math.floor((t1 - t0) / dt + 1e-6) + 1), t1)
    okp = {nm: np.isfinite(v) for nm, v in raw_p.items()}
    prot = {}
    for nm in names:
        out = np.interp(tg, proto.t, np.where(okp[nm], raw_p[nm], 0.0))
        valid = np.interp(tg, proto.t, okp[nm].astype(float)) > 0.999
        prot[nm] = np.where(valid, out, np.nan)

    lag = 0.0
    kmax = math.floor(max_lag_s / dt)
    if kmax > 0:
        if 2 * kmax + MIN_SAMPLES > tg.shape[0]:
            raise ComparisonError(f'max_lag_s {max_lag_s} s is too long for the overlap of '
                                  f'{t1 - t0:.4g} s')
        base = {nm: sim_at(nm, tg) for nm in names}

        def score(k: int) -> float:
            tot = 0.0
            for nm in names:
                a = base[nm]
                b = prot[nm]
                if k >= 0:
                    aa, bb = a[:a.shape[0] - k], b[k:]
                else:
                    aa, bb = a[-k:], b[:b.shape[0] + k]
                m = np.isfinite(aa) & np.isfinite(bb)
                if m.sum() < MIN_SAMPLES:
                    continue
                x, y = aa[m] - aa[m].mean(), bb[m] - bb[m].mean()
                den = math.sqrt(float(x @ x) * float(y @ y))
                if den > 0.0:
                    tot += float(x @ y) / den
            return tot

        scores = [score(k) for k in range(-kmax, kmax + 1)]
        kbest = int(np.argmax(scores)) - kmax

        def cost(lag_s: float) -> float:
            # sum of (1 - correlation): insensitive to offsets and gains between the two
            tot = 0.0
            for nm in names:
                a = sim_at(nm, tg - lag_s)
                b = prot[nm]
                m = np.isfinite(a) & np.isfinite(b)
                if m.sum() < MIN_SAMPLES:
                    tot += 1.0
                    continue
                x, y = a[m] - a[m].mean(), b[m] - b[m].mean()
                den = math.sqrt(float(x @ x) * float(y @ y))
                tot += 1.0 - (float(x @ y) / den if den > 0.0 else 0.0)
            return tot

        lag = kbest * dt
        lo, hi = (kbest - 1) * dt, (kbest + 1) * dt
        opt = minimize_scalar(cost, bounds=(max(lo, -max_lag_s), min(hi, max_lag_s)),
                              method='bounded', options={'xatol': dt * 1e-4})
        if float(opt.fun) < cost(lag):
            lag = float(opt.x)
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


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog='compare', description=(
        'Compare a simulated and a prototype recording signal by signal; write '
        'comparison.yaml and one overlay PNG per signal.'))
    ap.add_argument('sim_recording', help='rosbag2 bag or CSV log of the simulation')
    ap.add_argument('proto_recording', help='rosbag2 bag or CSV log of the prototype')
    ap.add_argument('--mapping-sim', help='topic/column mapping YAML of the sim recording')
    ap.add_argument('--mapping-proto', help='topic/column mapping YAML of the proto recording')
    ap.add_argument('--out', default='comparison', help='output directory (default: %(default)s)')
    ap.add_argument('--signals', nargs='+', help='signals to compare (default: all common)')
    ap.add_argument('--max-lag-s', type=float, default=0.05,
                    help='lag search range (s), 0 = none (default: %(default)s)')
    ap.add_argument('--no-plots', action='store_true', help='skip the PNG files')
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    """Command line ``compare <sim> <proto> [--mapping-sim] [--mapping-proto] [--out dir]``.

    Returns 0 on success, 2 on bad input (message on stderr, nothing written).
    """
    args = _parser().parse_args(argv)
    try:
        for label, p in (('sim recording', args.sim_recording),
                         ('proto recording', args.proto_recording),
                         ('sim mapping', args.mapping_sim),
                         ('proto mapping', args.mapping_proto)):
            if p is not None and not Path(p).exists():
                raise ComparisonError(f'{label} {p} does not exist')
        from joint_fdi.sources import load_recording
        sim = load_recording(Path(args.sim_recording), mapping=args.mapping_sim)
        proto = load_recording(Path(args.proto_recording), mapping=args.mapping_proto)
        result = compare(sim, proto, signals=args.signals, max_lag_s=args.max_lag_s)
    except (ValueError, OSError, ImportError) as err:
        print(f'compare: error: {err}', file=sys.stderr)
        return 2
    print(result.report())
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        (out / 'comparison.yaml').write_text(result.to_yaml())
        paths = [] if args.no_plots else result.plot(out)
    except OSError as err:
        print(f'compare: error: cannot write into {out}: {err}', file=sys.stderr)
        return 2
    print(f'\nwrote {out / "comparison.yaml"} and {len(paths)} plots')
    return 0


if __name__ == '__main__':
    sys.exit(main())
