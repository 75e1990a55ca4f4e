"""Parameter-change test of a recording against its commissioning (parameter-estimation FDI).

The residual tests of a commissioned joint have to stand above what its commissioning left
uncertain: a short log (one second at 100 Hz) gives cross-validated margins of several
thresholds, and a fault of the size of that uncertainty stays inside them.  Isermann's
parameter-estimation approach (Isermann 1984, "Process fault detection based on modeling and
estimation methods"; thesis sections 5.13-5.16 online) looks at the same data differently: the
recording's own model is identified with the commissioning's regressions
(:func:`joint_fdi.offline.commission_fit.fit_model`), and each parameter identified in both
is compared with its commissioned value, both with their standard errors:

    z = (theta_rec - theta_comm) / sqrt(se_rec^2 + se_comm^2)

A parameter has **changed** when ``|z|`` reaches ``sigmas`` (default 4: the standard errors come
from regression residuals that are not white, and a test of about twenty parameters per joint
must stay quiet on a healthy joint).  A change is a **fault** when its relative size also lies
outside the parameter's declared tolerance band (``config/fdi_tolerances.yaml``: the spread of
a real joint, or the drift a warm winding or an ageing bearing shows); inside the band it is a
**condition** (reported, never flagged).  A parameter without a declared band (the gear ratio,
the regressions' bias terms) is reported with its ``z``, not judged: the online residuals
(``est_n_rls``, the observers) watch those.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
import math

from joint_fdi.core.tolerances import ModelTolerances

#: |z| from which a parameter counts as changed
DEFAULT_SIGMAS = 4.0
#: estimates without a model field whose band is the motor friction's (kind 'friction')
MOTOR_FRICTION_ESTIMATES = ('F_c', 'F_v')
VERDICTS = ('fault', 'condition', 'unchanged', 'not judged')


@dataclass(frozen=True)
class ParameterChange:
    """One parameter of the recording against its commissioned value."""

    name: str
    field: str | None
    unit: str
    commissioned: float
    commissioned_std: float
    recording: float
    recording_std: float
    z: float
    relative: float                     # (recording - commissioned) / |commissioned|
    band: tuple[float, float] | None    # declared relative band (None: none declared)
    band_from: str                      # the tolerance entry
    verdict: str                        # one of VERDICTS

    def to_dict(self) -> dict:
        """The summary.yaml entry."""
        return {'parameter': self.name, 'field': self.field, 'unit': self.unit,
                'commissioned': _r(self.commissioned),
                'commissioned_std': _r(self.commissioned_std),
                'recording': _r(self.recording), 'recording_std': _r(self.recording_std),
                'z': _r(self.z), 'relative_change': _r(self.relative),
                'declared_band': list(self.band) if self.band else None,
                'band_from': self.band_from or None, 'verdict': self.verdict}

    def describe(self) -> str:
        """One line: what changed, by how much, and against which band."""
        band = (f'declared {self.band_from} band {100 * self.band[0]:+.0f}..'
                f'{100 * self.band[1]:+.0f} %' if self.band else 'no declared band')
        return (f'{self.name}: {self.commissioned:.4g} +- {self.commissioned_std:.2g} -> '
                f'{self.recording:.4g} +- {self.recording_std:.2g} {self.unit} '
                f'({100 * self.relative:+.0f} %, {self.z:+.1f} sigma; {band}): {self.verdict}')


def estimates_doc(estimates: Mapping) -> dict:
    """``commissioning.yaml``'s ``identified`` mapping of a fit's estimates.

    :func:`compare_parameters` reads it back.
    """
    return {n: {'value': float(e.value), 'std_error': float(e.std_error), 'unit': e.unit,
                'field': e.model_field or None, 'identified': bool(e.identifiable),
                'note': e.note} for n, e in estimates.items()}


def _r(x: float):
    return None if not math.isfinite(x) else round(float(x), 6)


def _bands(tolerances: ModelTolerances) -> tuple[dict, tuple | None]:
    """Relative bands per model field, and the motor friction's band."""
    by_field, friction = {}, None
    for e in tolerances.entries:
        if e.kind == 'relative':
            for f in e.fields:
                by_field[f] = ((e.lo, e.hi), e.name)
        elif e.kind == 'friction':
            friction = ((e.lo, e.hi), e.name)
    return by_field, friction


def compare_parameters(commissioned: Mapping[str, Mapping], estimates: Mapping,
                       tolerances: ModelTolerances, sigmas: float = DEFAULT_SIGMAS
                       ) -> list[ParameterChange]:
    """Every parameter identified both in the commissioning and in the recording.

    ``commissioned``: ``commissioning.yaml``'s ``identified`` mapping (name -> value,
    std_error, unit, field, identified); ``estimates``: the recording's
    :attr:`joint_fdi.offline.commission_fit.ModelFit.estimates`.
    """
    if not (sigmas > 0.0 and math.isfinite(sigmas)):
        raise ValueError(f'sigmas must be a positive number, got {sigmas!r}')
    by_field, friction = _bands(tolerances)
    out = []
    for name, c in commissioned.items():
        e = estimates.get(name)
        if e is None or not isinstance(c, Mapping) or c.get('identified') is not True \
                or not e.identifiable:
            continue
        try:
            v0, s0 = float(c.get('value', math.nan)), float(c.get('std_error', math.nan))
        except (TypeError, ValueError):
            continue          # a hand-edited entry that is not a number: nothing to compare
        v1, s1 = float(e.value), float(e.std_error)
        s = math.hypot(s0, s1)
        if not all(math.isfinite(x) for x in (v0, s0, v1, s1)) or s <= 0.0:
            continue
        z = (v1 - v0) / s
        rel = (v1 - v0) / abs(v0) if v0 != 0.0 else math.copysign(math.inf, v1 - v0)
        fld = c.get('field') or None
        band, band_from = (by_field.get(fld) if fld else None) or (
            friction if name in MOTOR_FRICTION_ESTIMATES else None) or (None, '')
        if band is None:
            verdict = 'not judged'
        elif abs(z) < sigmas:
            verdict = 'unchanged'
        elif v0 > 0.0 and band[0] <= rel <= band[1]:
            verdict = 'condition'
        elif v0 > 0.0:
            verdict = 'fault'
        else:
            # a band is relative to a physical (positive) value: a commissioned value at or
            # below zero (a regression's artefact) cannot carry one
            verdict = 'not judged'
        out.append(ParameterChange(name, fld, str(c.get('unit', e.unit)), v0, s0, v1, s1, z,
                                   rel, band, band_from, verdict))
    return out
