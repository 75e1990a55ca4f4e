"""Commissioning on the real voraus-AD recordings (../shared/data/voraus-ad/, read in place).

``fdi_commission`` on one normal sample, ``replay --commissioning`` on the other, both ways,
joints 1-6 with the prototype inputs (q, theta_m, tau_J = mean of the two torque sensors, i_q):
no flagged sample, no parameter fault.  Sample 12 (added axis friction) through either
commissioning: the parameter-change test names joint 1's link friction.
"""
from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from joint_fdi.core.signals import RESIDUAL_INDEX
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


def _replay(rec: str, joint: int, comm: Path):
    res = replay.replay(DATA / rec, mapping=MAPPING, joint=joint, commissioning=comm,
                        out_dir=None)
    assert res.exit_code == 0 and res.output is not None
    return res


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
    # the drive's logged velocities are checked against the positions' derivatives (they agree
    # on these logs) and, the mapping not asking for it, not used in the regressions
    for name in ('dq', 'dtheta_m'):
        (note,) = info['logged_velocities'][name]
        assert note.startswith(f'logged {name} agrees; the regressions use the derivative'), note
    # the change tests of an RLS estimate are not commissioned; the estimates and the damping
    # torque get no operating-point envelope (their size is not the sample's operating point)
    assert 'one commissioning run does not show' in comm.disabled['cusum_est_n_rls']
    for name in ('est_k_rls', 'est_n_rls', 'obs_tau_d'):
        assert comm.thresholds.dyn_base[RESIDUAL_INDEX[name]] == float('inf'), name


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
    old = _commission(tmp_path, NORMAL[0], 1)
    info = old / 'commissioning.yaml'
    info.write_text(info.read_text().replace('format: 2', 'format: 1', 1))
    with pytest.raises(CommissioningError, match='format 1, this FDI reads format 2: '
                       'commission the joint again'):
        load_commissioning(old)
    for bad in ('0', '-2', 'nan'):
        assert replay.main([str(DATA / NORMAL[0]), '--mapping', str(MAPPING), '--joint', '1',
                            '--parameter-sigmas', bad, '--out', str(tmp_path / 'o')]) == 2
    assert not (tmp_path / 'o').exists()


def test_held_out_normal_sample_is_clean(tmp_path):
    """Commissioned on one normal sample, the other has 0 flagged samples and no parameter
    that changed beyond its tolerance, joints 1-6."""
    flagged, faults = {}, {}
    for a, b in (NORMAL, NORMAL[::-1]):
        for j in JOINTS:
            res = _replay(b, j, _commission(tmp_path, a, j))
            flagged[(b, j)] = int(res.output.flags.any(axis=1).sum())
            faults[(b, j)] = [c.describe() for c in res.parameter_faults]
            assert res.parameter_changes['changes'], (b, j, res.parameter_changes['note'])
    assert all(v == 0 for v in flagged.values()), flagged
    assert not any(faults.values()), faults


@pytest.mark.parametrize('commissioned_on', NORMAL)
def test_friction_anomaly_is_found_on_its_axis(tmp_path, commissioned_on):
    """Sample 12's added friction, from either commissioning: re-identified on sample 12, joint
    1's link Coulomb friction lies more than 4 standard errors above the commissioned value
    and more than its declared tolerance (+50 %) above it: a fault of joint 1's link friction.
    No other joint shows a parameter fault or a flagged sample.  (Joint 1's residual tests
    stay below their thresholds: a one-second commissioning leaves cross-validated margins
    of about four above the ~2 N m the friction adds to the link-side balance.)"""
    found = {}
    for j in JOINTS:
        res = _replay(ANOMALY, j, _commission(tmp_path, commissioned_on, j))
        found[j] = [c for c in res.parameter_faults]
        if j != 1:
            assert int(res.output.flags.any(axis=1).sum()) == 0, (j, res.events)
    assert [c.name for c in found[1]] == ['F_cl'], found
    c = found[1][0]
    assert c.field == 'link_coulomb_friction_nm' and c.relative > 0.5 and c.z > 4.0
    assert all(not v for j, v in found.items() if j != 1), found


def test_replay_says_when_its_velocities_differ_from_the_commissioning(tmp_path):
    """Commissioned with the logged velocities checked only, replayed with a mapping that uses
    them: the parameter test says the two identifications differ and how to align them."""
    comm = _commission(tmp_path, NORMAL[0], 1)
    doc = yaml.safe_load(MAPPING.read_text())
    doc['fdi_mapping']['velocity_use'] = 'identification'
    using = tmp_path / 'mapping_using_velocities.yaml'
    using.write_text(yaml.safe_dump(doc))
    same = replay.replay(DATA / NORMAL[1], mapping=MAPPING, joint=1, commissioning=comm,
                         out_dir=None).parameter_changes
    other = replay.replay(DATA / NORMAL[1], mapping=using, joint=1, commissioning=comm,
                          out_dir=None).parameter_changes
    assert same['note'] == '' and 'agrees' in same['logged_velocities']['dq'][0]
    assert 'logged dq used' in other['logged_velocities']['dq'][0]
    assert 'differ in the logged velocities they use (none against dq, dtheta_m)' in \
        other['note'], other['note']
