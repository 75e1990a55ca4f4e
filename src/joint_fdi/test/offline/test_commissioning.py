"""Commissioning on the real voraus-AD recordings (../shared/data/voraus-ad/, read in place).

``fdi_commission`` on one normal sample, ``replay --commissioning`` on the other, both ways,
joints 1-6 with the prototype inputs (q, theta_m, tau_J = mean of the two torque sensors, i_q).
"""
from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from joint_fdi.io.commissioning_folder import CommissioningError, load_commissioning
from joint_fdi.offline import commission_cli, replay

DATA = Path(__file__).resolve().parents[5] / 'shared' / 'data' / 'voraus-ad'
MAPPING = Path(__file__).resolve().parents[2] / 'joint_fdi' / 'config' / 'mapping_voraus_ad.yaml'
NORMAL = ('voraus_sample755_normal.csv', 'voraus_sample1702_normal.csv')
ANOMALY = 'voraus_sample12_anomaly.csv'
JOINTS = range(1, 7)

pytestmark = pytest.mark.skipif(not DATA.is_dir(), reason=f'no voraus-AD data at {DATA}')


def _commission(tmp_path: Path, rec: str, joint: int) -> Path:
    out = tmp_path / f'comm_{Path(rec).stem}_{joint}'
    rc = commission_cli.main([str(DATA / rec), '--mapping', str(MAPPING), '--joint', str(joint),
                              '--out', str(out), '--no-plots'])
    assert rc == 0
    return out


def _flagged(tmp_path: Path, rec: str, joint: int, comm: Path) -> int:
    out = tmp_path / f'replay_{Path(rec).stem}_{joint}_{comm.name}'
    res = replay.replay(DATA / rec, mapping=MAPPING, joint=joint, commissioning=comm,
                        out_dir=None)
    assert res.exit_code == 0 and res.output is not None
    del out
    return int(res.output.flags.any(axis=1).sum())


def test_commissioning_folder_is_complete_and_honest(tmp_path):
    """The folder loads; unidentified parameters are listed and their residuals disabled."""
    comm = load_commissioning(_commission(tmp_path, NORMAL[0], 2))
    info = yaml.safe_load((comm.folder / 'commissioning.yaml').read_text())['fdi_commissioning']
    assert info['motor_angle_side'] == 'link'
    assert abs(comm.period_s - 0.01007) < 1e-4          # estimated over the file, not 10 ms
    assert comm.disabled, 'a one-second log cannot identify everything'
    for name, why in comm.disabled.items():
        assert why, name
    not_identified = [n for n, e in info['identified'].items() if not e['identified']]
    assert not_identified
    assert (comm.folder / 'report.md').read_text().count('| ') > 10


def test_bad_commissioning_folder_is_refused(tmp_path):
    """A folder that is not a commissioning names what is missing."""
    with pytest.raises(CommissioningError, match='commissioning.yaml is missing'):
        (tmp_path / 'x').mkdir()
        (tmp_path / 'x' / 'fdi_params.yaml').write_text('a: 1')
        (tmp_path / 'x' / 'fdi_thresholds.yaml').write_text('a: 1')
        load_commissioning(tmp_path / 'x')
    assert replay.main([str(DATA / NORMAL[0]), '--mapping', str(MAPPING), '--joint', '1',
                        '--commissioning', str(tmp_path / 'nowhere'),
                        '--out', str(tmp_path / 'o')]) == 2


def test_held_out_normal_sample_is_clean(tmp_path):
    """Commissioned on one normal sample, the other has 0 flagged samples, joints 1-6."""
    flagged = {}
    for a, b in (NORMAL, NORMAL[::-1]):
        for j in JOINTS:
            flagged[(b, j)] = _flagged(tmp_path, b, j, _commission(tmp_path, a, j))
    assert all(v == 0 for v in flagged.values()), flagged


def _flagged_joints(tmp_path: Path, commissioned_on: str) -> dict[int, int]:
    return {j: _flagged(tmp_path, ANOMALY, j, _commission(tmp_path, commissioned_on, j))
            for j in JOINTS}


def test_friction_anomaly_is_found_on_its_axis(tmp_path):
    """Commissioned on sample 755, sample 12 flags joint 1 (the axis with the added friction:
    at rest its i_q sits 0.8 A below the normal samples' for the same joint torque) and no
    other joint."""
    flagged = _flagged_joints(tmp_path, NORMAL[0])
    assert flagged[1] > 0, flagged
    assert all(v == 0 for j, v in flagged.items() if j != 1), flagged


@pytest.mark.xfail(strict=True, reason='commissioned on sample 1702 (1 s) joint 1\'s torque '
                   'constant is not identified (its errors-in-variables bracket is wider than '
                   'the value), so its motor-side residuals are disabled, and the '
                   'cross-validated margins of the rest (its acceleration phase) hide the '
                   'anomaly')
def test_friction_anomaly_is_found_from_the_other_commissioning(tmp_path):
    """The same from a commissioning on sample 1702."""
    flagged = _flagged_joints(tmp_path, NORMAL[1])
    assert flagged[1] > 0 and all(v == 0 for j, v in flagged.items() if j != 1), flagged
