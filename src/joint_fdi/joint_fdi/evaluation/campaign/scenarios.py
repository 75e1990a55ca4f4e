"""Campaign scenarios: the self-contained unit of work and the grid.

A :class:`Scenario` is one fault (or none) at one onset on one operating point and one plant
(the nominal joint, or one drawn from the parameter envelope: ``plant='spread:<seed>'``); the
grid (:func:`campaign_grid`, :func:`preset_grid`) is what ``campaign`` runs
(:mod:`joint_fdi.evaluation.campaign.runner`).
"""
from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence
import dataclasses
from dataclasses import dataclass
import hashlib
import json
import math
from typing import Any

import yaml

from joint_fdi.evaluation.fault_cases import (
    PROTOTYPE_INPUTS, SOFTWARE_HEALTHY, SOFTWARE_KINDS, SOFTWARE_TARGETS, Case, catalogue_cases,
    prototype_cases,
)
from joint_fdi.evaluation.simulated_runs import PLANT_NOMINAL, parse_plant, plant_name

TRAJECTORIES = ('thesis', 'prototype')
#: FDI inputs of each variant (None: every signal the graph carries)
VARIANTS = {'full': None, 'prototype': PROTOTYPE_INPUTS}
LEVELS = (0.5, 1.0, 2.0)
ONSETS_S = (1.0, 1.5, 2.0)
DURATION_S = 3.0
SEEDS = (0,)
LOADS_NM = (0.0, 5.0)
FAULT_FREE_MINUTES = 30.0
FAULT_FREE_DURATION_S = 8.0
#: first seed of the fault-free runs: the shipped thresholds were calibrated on seeds 0-4 and
#: the false-alarm tests use 10-12, so these runs are data neither has seen
FAULT_FREE_SEED0 = 100
SUMMARIES = 'summaries.jsonl'
#: the plant axes of the grid: the reference joint, or plants drawn from the parameter envelope
PLANT_AXES = ('nominal', 'spread')
#: spread seeds of the grid's ``spread`` axis (``campaign --spread-seeds``)
SPREAD_SEEDS = tuple(range(30))
#: the model the FDI runs on: the shipped one, or one commissioned (fdi_commission's
#: :func:`joint_fdi.offline.commissioning.commission`) on a fault-free run of the scenario's
#: plant with another noise seed (:func:`joint_fdi.evaluation.campaign.worker.commissioned`)
FDI_MODELS = ('nominal', 'commissioned')
FDI_MODEL_UNAVAILABLE: dict[str, str] = {}
#: the commissioning run of a scenario uses noise seed ``seed + COMMISSION_SEED_OFFSET``
COMMISSION_SEED_OFFSET = 5000
#: duration of the commissioning run [s]
COMMISSION_DURATION_S = 8.0
_FIELDS = ('id', 'fault', 'onset_s', 'trajectory', 'seed', 'load_nm', 'duration_s', 'variant')
#: fields added later, with their defaults: a scenario at the default is written without them
#: into its id, so the ids (and records) of nominal scenarios stay what they were
_AXES = {'plant': PLANT_NOMINAL, 'fdi_model': 'nominal'}


class CampaignError(ValueError):
    """Bad input to the campaign (scenario fields, grid options, records)."""


def _num(name: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise CampaignError(f'{name} must be a finite number, got {v!r}')
    return float(v)


def _canonical(v: Any) -> Any:
    """Numbers as floats (1 and 1.0 are the same scenario), mappings with sorted keys."""
    if isinstance(v, dict):
        return {str(k): _canonical(v[k]) for k in sorted(v, key=str)}
    if isinstance(v, (list, tuple)):
        return [_canonical(x) for x in v]
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return float(v)
    return v


# ----------------------------------------------------------------------------- scenario
@dataclass(frozen=True)
class Scenario:
    """One run of the campaign: a fault (or none) on one operating point.

    Parameters
    ----------
    fault
        One entry of :meth:`joint_faults.schedule.Schedule.from_dict`'s ``faults`` list (its
        ``start_s`` is set to ``onset_s``), or None for a fault-free run.  Only its shape is
        checked here; the schedule validates the fields when the scenario runs.
    onset_s
        Fault onset in s, ``0 <= onset_s < duration_s``; None for a fault-free run.
    trajectory
        ``'thesis'`` or ``'prototype'``.
    seed
        Simulation seed (sensor and drive noise), integer in [0, 2^31).
    load_nm
        Constant link load torque in N m (``mechanics.load_torque_nm``).
    duration_s
        Simulated time in s, in (0, 3600].
    variant
        FDI inputs: ``'full'`` every signal, ``'prototype'`` q, theta_m, tau_J and i_q.
    plant
        ``'nominal'`` (the reference joint, the FDI's own model) or ``'spread:<seed>'``: a
        plant drawn from the parameter envelope with that seed
        (:func:`joint_fdi.evaluation.simulated_runs.plant_params`); the controller and the
        FDI keep the nominal model and thresholds.
    fdi_model
        ``'nominal'``: the shipped FDI parameters and thresholds.  ``'commissioned'``: a model
        commissioned on a fault-free run of the same plant, trajectory and load with another
        noise seed (:data:`COMMISSION_SEED_OFFSET`).
    id
        Derived from the content (kind, target and a hash); a given id must match it.
    """

    fault: dict | None
    onset_s: float | None
    trajectory: str = 'thesis'
    seed: int = 0
    load_nm: float = 0.0
    duration_s: float = DURATION_S
    variant: str = 'full'
    plant: str = PLANT_NOMINAL
    fdi_model: str = 'nominal'
    id: str = ''

    def __post_init__(self) -> None:
        dur = _num('duration_s', self.duration_s)
        if not 0.0 < dur <= 3600.0:
            raise CampaignError(f'duration_s must be in (0, 3600] s, got {dur:g}')
        if self.trajectory not in TRAJECTORIES:
            raise CampaignError(f'unknown trajectory {self.trajectory!r} (one of '
                                f'{", ".join(TRAJECTORIES)})')
        if self.variant not in VARIANTS:
            raise CampaignError(f'unknown variant {self.variant!r} (one of {", ".join(VARIANTS)})')
        seed = self.seed
        if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2 ** 31:
            raise CampaignError(f'seed must be an integer in [0, 2^31), got {seed!r}')
        self._check_plant_and_model()
        object.__setattr__(self, 'duration_s', dur)
        object.__setattr__(self, 'load_nm', _num('load_nm', self.load_nm))
        fault = self.fault
        if fault is None:
            if self.onset_s is not None:
                raise CampaignError('a fault-free scenario has no onset_s (give None)')
        else:
            if not isinstance(fault, dict) or not all(isinstance(k, str) for k in fault):
                raise CampaignError(f'fault must be a mapping of field names, got {fault!r}')
            if not isinstance(fault.get('kind'), str):
                raise CampaignError(f'fault needs a kind (a catalogue kind name), got {fault!r}')
            if self.onset_s is None:
                raise CampaignError('a scenario with a fault needs onset_s')
            onset = _num('onset_s', self.onset_s)
            if not 0.0 <= onset < dur:
                raise CampaignError(f'onset_s must be in [0, duration_s = {dur:g}) s, got '
                                    f'{onset:g}')
            if 'start_s' in fault and fault['start_s'] != onset:
                raise CampaignError(f'fault start_s {fault["start_s"]!r} differs from onset_s '
                                    f'{onset:g} (give only onset_s)')
            if fault['kind'] in SOFTWARE_KINDS and fault.get('target') not in SOFTWARE_TARGETS:
                raise CampaignError(f'a {fault["kind"]} fault acts on one of '
                                    f'{", ".join(SOFTWARE_TARGETS)}, got {fault.get("target")!r}')
            fault = yaml.safe_load(yaml.safe_dump(fault))   # a private, YAML-clean copy
            fault['start_s'] = onset
            object.__setattr__(self, 'onset_s', onset)
            object.__setattr__(self, 'fault', fault)
        expected = self._content_id()
        if self.id and self.id != expected:
            raise CampaignError(f'scenario id {self.id!r} does not match its content (expected '
                                f'{expected!r}); drop the id to derive it')
        object.__setattr__(self, 'id', expected)

    def _check_plant_and_model(self) -> None:
        """Validate ``plant`` (kept in its canonical spelling) and ``fdi_model``."""
        try:
            object.__setattr__(self, 'plant', plant_name(parse_plant(self.plant)))
        except ValueError as err:
            raise CampaignError(str(err)) from None
        if self.fdi_model not in FDI_MODELS:
            raise CampaignError(f'unknown fdi_model {self.fdi_model!r} (one of '
                                f'{", ".join(FDI_MODELS)})')
        if self.fdi_model in FDI_MODEL_UNAVAILABLE:
            raise CampaignError(FDI_MODEL_UNAVAILABLE[self.fdi_model])

    def _content_id(self) -> str:
        body = {f: getattr(self, f) for f in _FIELDS if f != 'id'}
        body['seed'] = int(self.seed)
        body.update({f: getattr(self, f) for f, default in _AXES.items()
                     if getattr(self, f) != default})
        digest = hashlib.sha256(json.dumps(_canonical(body), sort_keys=True).encode()).hexdigest()
        head = ('fault_free' if self.fault is None
                else f'{self.fault["kind"]}-{self.fault.get("target", "default")}')
        return f'{head}-{digest[:12]}'

    @property
    def spread_seed(self) -> int | None:
        """The seed the plant is drawn with (None: the nominal plant)."""
        return parse_plant(self.plant)

    @property
    def software(self) -> bool:
        """The fault is a software-side manipulation of the recorded signal, not of the plant.

        Thesis Table 6.2 "software", :data:`joint_fdi.evaluation.fault_cases.SOFTWARE_KINDS`.
        """
        return self.fault is not None and self.fault['kind'] in SOFTWARE_KINDS

    def schedule_dict(self) -> dict:
        """The mapping for :meth:`joint_faults.schedule.Schedule.from_dict`.

        A software fault acts after the simulation: its schedule is empty.
        """
        if self.fault is None or self.software:
            return {'faults': []}
        return {'faults': [dict(self.fault)]}

    def to_dict(self) -> dict:
        """Plain mapping (YAML/JSON safe); :meth:`from_dict` gives the scenario back."""
        return {f: getattr(self, f) for f in _FIELDS + tuple(_AXES)}

    @classmethod
    def from_dict(cls, d: Any) -> Scenario:
        """A scenario from :meth:`to_dict`'s mapping (CampaignError on unknown/missing fields)."""
        if not isinstance(d, dict):
            raise CampaignError(f'a scenario must be a mapping, got {type(d).__name__}')
        known = _FIELDS + tuple(_AXES)
        unknown = sorted(set(d) - set(known))
        if unknown:
            raise CampaignError(f'unknown scenario field {unknown[0]!r} (known: '
                                f'{", ".join(known)})')
        for f in ('fault', 'onset_s'):
            if f not in d:
                raise CampaignError(f'scenario field {f!r} missing (null for a fault-free run)')
        return cls(**d)

    def to_yaml(self) -> str:
        """YAML text of :meth:`to_dict`."""
        return yaml.safe_dump(self.to_dict(), sort_keys=False)

    @classmethod
    def from_yaml(cls, text: str) -> Scenario:
        """Inverse of :meth:`to_yaml`."""
        try:
            d = yaml.safe_load(text)
        except yaml.YAMLError as err:
            raise CampaignError(f'scenario is not valid YAML: {err}') from err
        return cls.from_dict(d)


# ----------------------------------------------------------------------------- the grid
def scaled_magnitude(kind_name: str, target: str, magnitude: float, level: float) -> float:
    """``magnitude`` (the table's) at severity ``level``, clipped into the catalogue range.

    A software fault (:data:`joint_fdi.evaluation.fault_cases.SOFTWARE_KINDS`) has no catalogue
    range: its deviation from the healthy value (gain 1, offset 0) is scaled, unclipped.
    """
    if kind_name in SOFTWARE_HEALTHY:
        h = SOFTWARE_HEALTHY[kind_name]
        return float(h + level * (magnitude - h))
    from joint_faults.catalogue import KINDS
    kind = KINDS[kind_name]
    lo, hi = kind.magnitude_range(target)
    h = kind.healthy
    m = magnitude / level if h >= hi else h + level * (magnitude - h)
    return float(min(max(m, lo), hi))


#: grid presets: the fault cases, and the trajectories and FDI variants they run on unless the
#: caller gives others.  ``catalogue``: every kind of the fault catalogue (the detection tables'
#: cases), every signal, both trajectories (chapter 5 / Tables 5.2, 5.3).  ``prototype``: the
#: faults of thesis Table 6.2 (software shutdown / amplification / offset of q, theta_m, tau_J
#: and i_q, unplugged sensors, friction gain) on the prototype's inputs q, theta_m, tau_J, i_q
#: and its trajectory (chapter 6 / Tables 6.3-6.5).
PRESETS = {
    'catalogue': {'cases': catalogue_cases, 'trajectories': TRAJECTORIES,
                  'variants': ('full',)},
    'prototype': {'cases': prototype_cases, 'trajectories': ('prototype',),
                  'variants': ('prototype',)},
}


def preset_grid(preset: str = 'catalogue', **kwargs: Any) -> list[Scenario]:
    """:func:`campaign_grid` of a preset (:data:`PRESETS`).

    ``kwargs`` override its defaults (``trajectories=None`` / ``variants=None`` keep the
    preset's; ``cases=[]``: no fault scenarios, the fault-free runs only).
    """
    if preset not in PRESETS:
        raise CampaignError(f'unknown preset {preset!r} (one of {", ".join(PRESETS)})')
    p = PRESETS[preset]
    for key in ('trajectories', 'variants', 'cases'):
        if kwargs.get(key) is None:
            kwargs[key] = p[key]() if key == 'cases' else p[key]
    return campaign_grid(**kwargs)


def campaign_grid(kinds: Iterable[str] | None = None, targets: Iterable[str] | None = None,
                  levels: Sequence[float] = LEVELS, onsets_s: Sequence[float] = ONSETS_S,
                  trajectories: Sequence[str] = TRAJECTORIES, seeds: Sequence[int] = SEEDS,
                  loads_nm: Sequence[float] = LOADS_NM, variants: Sequence[str] = ('full',),
                  duration_s: float = DURATION_S,
                  fault_free_minutes: float = FAULT_FREE_MINUTES,
                  fault_free_duration_s: float = FAULT_FREE_DURATION_S,
                  cases: Sequence[Case] | None = None, plants: Sequence[str] = ('nominal',),
                  spread_seeds: Sequence[int] = SPREAD_SEEDS,
                  fdi_model: str = 'nominal') -> list[Scenario]:
    """The scenarios of a campaign (faults first, then the fault-free runs; per plant axis).

    Parameters
    ----------
    kinds, targets
        Kinds / targets to keep of the cases (None: all).
    levels
        Magnitude levels, factors > 0 on the table's fault size (see the module docstring).
    onsets_s
        Fault onsets in s, each in [0, duration_s).
    trajectories, seeds, loads_nm, variants
        The operating points: trajectory names, simulation seeds, link loads in N m and FDI
        variants; every fault runs on each combination.
    duration_s
        Length of a fault run in s.
    fault_free_minutes
        Simulated minutes of fault-free runs (0: none), spread evenly over trajectories x
        loads x variants, each run ``fault_free_duration_s`` long with its own seed from
        :data:`FAULT_FREE_SEED0` on.
    cases
        The fault cases (:class:`joint_fdi.evaluation.fault_cases.Case`); None: every catalogue kind
        (:func:`joint_fdi.evaluation.fault_cases.catalogue_cases`).  See also :func:`preset_grid`.
    plants
        The plant axes (:data:`PLANT_AXES`): ``'nominal'`` runs the grid on the reference
        joint (the scenarios and ids of a campaign without this axis); ``'spread'`` runs it
        again on plants drawn from the parameter envelope.  There each fault scenario gets
        one spread seed of ``spread_seeds``, picked by the hash of its nominal content (so
        the pairing does not depend on which kinds are chosen), and the k-th fault-free run
        of each trajectory x load x variant the seed ``spread_seeds[k % len]``;
        ``fault_free_minutes`` holds for each axis.
    spread_seeds
        Seeds of the ``'spread'`` axis, integers in [0, 2^31).
    fdi_model
        The FDI's model in every scenario (:data:`FDI_MODELS`; only ``'nominal'`` runs yet).
    """
    cases = _select_cases(catalogue_cases() if cases is None else list(cases), kinds, targets)
    for name, values in (('levels', levels), ('onsets', onsets_s),
                         ('trajectories', trajectories), ('seeds', seeds), ('loads', loads_nm),
                         ('variants', variants)):
        if len(values) == 0:
            raise CampaignError(f'no {name} given')
    for lv in levels:
        if not _num('level', lv) > 0.0:
            raise CampaignError(f'magnitude levels must be > 0, got {lv:g}')
    ff_min = _num('fault_free_minutes', fault_free_minutes)
    if ff_min < 0.0:
        raise CampaignError(f'fault_free_minutes must be >= 0, got {ff_min:g}')
    axes = _plant_axes(plants, spread_seeds)
    points = [(tr, s, ld, v) for tr in trajectories for s in seeds for ld in loads_nm
              for v in variants]
    faulty = list(_fault_scenarios(cases, levels, onsets_s, points, duration_s))
    free = list(_fault_free_scenarios(ff_min, fault_free_duration_s, trajectories, loads_nm,
                                      variants)) if ff_min > 0.0 else []
    out: dict[str, Scenario] = {}
    for group, pick in ((faulty, _hashed_seed), (free, _cycled_seed)):
        for axis in axes:
            for sc in group:
                plant = 'nominal' if axis is None else plant_name(pick(sc, axis))
                if plant != sc.plant or fdi_model != sc.fdi_model:
                    sc = dataclasses.replace(sc, plant=plant, fdi_model=fdi_model, id='')
                out.setdefault(sc.id, sc)
    return list(out.values())


def _plant_axes(plants: Sequence[str], spread_seeds: Sequence[int]
                ) -> list[tuple[int, ...] | None]:
    """The plant axes: None for the nominal one, the spread seeds for the spread one."""
    plants = list(plants)
    if not plants:
        raise CampaignError('no plants given')
    bad = [p for p in plants if p not in PLANT_AXES]
    if bad:
        raise CampaignError(f'unknown plant axis {bad[0]!r} (one of {", ".join(PLANT_AXES)})')
    if len(set(plants)) != len(plants):
        raise CampaignError(f'a plant axis is given twice in {", ".join(plants)}')
    if 'spread' in plants:
        seeds = list(spread_seeds)
        if not seeds:
            raise CampaignError('no spread seeds given')
        for s in seeds:
            if isinstance(s, bool) or not isinstance(s, int) or not 0 <= s < 2 ** 31:
                raise CampaignError(f'spread seeds must be integers in [0, 2^31), got {s!r}')
    return [None if p == 'nominal' else tuple(spread_seeds) for p in plants]


def _hashed_seed(sc: Scenario, seeds: tuple[int, ...]) -> int:
    """The spread seed of a fault scenario: picked by its (nominal) content hash."""
    return seeds[int(sc.id.rsplit('-', 1)[1], 16) % len(seeds)]


def _cycled_seed(sc: Scenario, seeds: tuple[int, ...]) -> int:
    """The spread seed of the k-th fault-free run of its operating point."""
    return seeds[(sc.seed - FAULT_FREE_SEED0) % len(seeds)]


def _select_cases(cases: list[Case], kinds: Iterable[str] | None,
                  targets: Iterable[str] | None) -> list[Case]:
    """The cases of the chosen kinds and targets (None: all); an unknown one is an error."""
    for what, chosen, attr in (('kind', kinds, 'kind'), ('target', targets, 'target')):
        if chosen is None:
            continue
        chosen = list(chosen)
        if not chosen:
            raise CampaignError(f'no {what} given')
        known = {getattr(c, attr) for c in cases}
        bad = [x for x in chosen if x not in known]
        if bad:
            raise CampaignError(f'no table case has the {what} {bad[0]!r} (known: '
                                f'{", ".join(sorted(known))})')
        cases = [c for c in cases if getattr(c, attr) in chosen]
    return cases


def _fault_scenarios(cases: Sequence[Case], levels: Sequence[float],
                     onsets_s: Sequence[float], points: Sequence[tuple],
                     duration_s: float) -> Iterator[Scenario]:
    """Every case at every level (once without a size), onset and operating point."""
    for case in cases:
        for lv in (levels if case.magnitude is not None else (None,)):
            fault = case.spec(0.0)
            fault['id'] = 'campaign'
            if lv is not None:
                fault['magnitude'] = scaled_magnitude(case.kind, case.target, case.magnitude, lv)
            for onset in onsets_s:
                for tr, s, ld, v in points:
                    yield Scenario(dict(fault, start_s=float(onset)), float(onset), tr, s, ld,
                                   duration_s, v)


def _fault_free_scenarios(minutes: float, duration_s: float, trajectories: Sequence[str],
                          loads_nm: Sequence[float], variants: Sequence[str]
                          ) -> Iterator[Scenario]:
    """``minutes`` of fault-free runs spread evenly over trajectories x loads x variants."""
    combos = [(tr, ld, v) for tr in trajectories for ld in loads_nm for v in variants]
    per = math.ceil(minutes * 60.0 / _num('fault_free_duration_s', duration_s) / len(combos))
    for tr, ld, v in combos:
        for k in range(per):
            yield Scenario(None, None, tr, FAULT_FREE_SEED0 + k, ld, duration_s, v)
