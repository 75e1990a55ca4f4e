"""The commissioning folder: what ``fdi_commission`` writes and replay and the FDI node read.

A folder holds ``fdi_params.yaml`` (a ROS 2 parameter file), ``fdi_thresholds.yaml`` and
``commissioning.yaml``: the residuals disabled (name -> reason), the identified parameters with
their standard errors, the sample period it was commissioned at, the recordings, the mapping and
the motor-angle side.  :func:`load_commissioning` checks the three files and names the one that
is wrong.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from joint_fdi.core.params import FdiParameterError, FdiParams, dump_fdi_params, load_fdi_params
from joint_fdi.core.signals import RESIDUAL_INDEX
from joint_fdi.core.thresholds import ThresholdError, Thresholds

PARAMS_FILE = 'fdi_params.yaml'
THRESHOLDS_FILE = 'fdi_thresholds.yaml'
INFO_FILE = 'commissioning.yaml'
#: 2: est_k_rls / est_n_rls read beyond their confidence interval (thresholds of format 1 were
#: calibrated on the raw estimates)
FORMAT = 2


class CommissioningError(ValueError):
    """A commissioning folder is missing or invalid; the message names the file."""


@dataclass
class CommissionedFdi:
    """The FDI of a commissioned joint."""

    folder: Path
    params: FdiParams
    thresholds: Thresholds
    disabled: dict
    info: dict = field(default_factory=dict)

    @property
    def period_s(self) -> float:
        """The sample period the joint was commissioned at."""
        return self.params.processing.sample_period_s


def write_commissioning(folder: str | Path, params: FdiParams, thresholds: Thresholds,
                        disabled: Mapping[str, str], info: Mapping[str, Any]) -> Path:
    """Write the three files into ``folder`` (created); returns the folder."""
    d = Path(folder)
    d.mkdir(parents=True, exist_ok=True)
    dump_fdi_params(params, d / PARAMS_FILE)
    thresholds.save(d / THRESHOLDS_FILE)
    doc = {'fdi_commissioning': {'format': FORMAT, **dict(info),
                                 'disabled': {k: str(v) for k, v in disabled.items()}}}
    (d / INFO_FILE).write_text(yaml.safe_dump(doc, sort_keys=False, width=100))
    return d


def load_commissioning(folder: str | Path) -> CommissionedFdi:
    """Read a commissioning folder.

    Raises
    ------
    CommissioningError
        The folder or one of its files is missing or invalid (the message names it).
    """
    d = Path(folder)
    if not d.is_dir():
        raise CommissioningError(f'{d}: no such commissioning folder (fdi_commission --out '
                                 'writes one)')
    for name in (PARAMS_FILE, THRESHOLDS_FILE, INFO_FILE):
        if not (d / name).is_file():
            raise CommissioningError(f'{d}: not a commissioning folder: {name} is missing')
    try:
        params = load_fdi_params(d / PARAMS_FILE)
    except FdiParameterError as err:
        raise CommissioningError(f'{d / PARAMS_FILE}: {err}') from err
    try:
        thresholds = Thresholds.load(d / THRESHOLDS_FILE)
    except (ThresholdError, OSError) as err:
        raise CommissioningError(f'{d / THRESHOLDS_FILE}: {err}') from err
    info = _info(d / INFO_FILE)
    disabled = info.pop('disabled', {}) or {}
    if not isinstance(disabled, Mapping) or not all(k in RESIDUAL_INDEX for k in disabled):
        bad = [k for k in disabled if k not in RESIDUAL_INDEX] if isinstance(
            disabled, Mapping) else disabled
        raise CommissioningError(f'{d / INFO_FILE}: fdi_commissioning.disabled must map residual '
                                 f'names to reasons; unknown: {bad!r}')
    return CommissionedFdi(d, params, thresholds, {str(k): str(v) for k, v in disabled.items()},
                           info)


def _info(path: Path) -> dict:
    try:
        doc = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as err:
        raise CommissioningError(f'{path}: cannot read: {err}') from err
    body = doc.get('fdi_commissioning') if isinstance(doc, Mapping) else None
    if not isinstance(body, Mapping):
        raise CommissioningError(f'{path}: expected a top-level mapping "fdi_commissioning"')
    if body.get('format') != FORMAT:
        raise CommissioningError(f'{path}: format {body.get("format")!r}, this FDI reads '
                                 f'format {FORMAT}: commission the joint again (fdi_commission)')
    return dict(body)
