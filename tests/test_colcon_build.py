"""Build the workspace with colcon, as a ROS 2 user would, and check what lands where.

Everything colcon writes goes to a temporary directory (``--build-base``, ``--install-base``,
``--log-base``); colcon runs from the workspace root so that ``./colcon.meta`` applies.
"""

from __future__ import annotations

import ast
import json
import os
from pathlib import Path
import shutil
import subprocess
import sys

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXECUTABLES = {
    'joint_msgs_py': {'bag_reindex'},
    'joint_sim': {'simulate', 'benchmark', 'recorder', 'plant', 'sensors', 'controller'},
    'joint_faults': {'fault_manager', 'faults'},
    'joint_fdi': {'fdi', 'play', 'replay', 'identify', 'fdi_commission', 'compare',
                  'fdi_calibrate', 'fdi_table', 'fdi_benchmark', 'campaign', 'campaign_report',
                  'supervisor', 'fdi_reaction_benchmark', 'fdi_isolability',
                  'campaign_reisolate', 'campaign_twins'},
    'joint_bringup': {'run_graph', 'graph_benchmark', 'fdi_node_benchmark', 'joint_container',
                      'graph_picture', 'param_probe'},
}
BUILD_TIMEOUT_S = 240.0
TEST_TIMEOUT_S = 120.0
IMPORT_TIMEOUT_S = 60.0
COLCON_OUTPUTS = ('build', 'install', 'log')


def _colcon(base: Path, *args: str, timeout_s: float) -> subprocess.CompletedProcess[str]:
    """Run colcon from the workspace root with all of its output under ``base``."""
    exe = shutil.which('colcon') or str(Path(sys.executable).with_name('colcon'))
    # a private COLCON_HOME keeps the user's defaults.yaml and *.meta files out of the run
    env = dict(os.environ, COLCON_HOME=str(base / 'colcon_home'))
    verb, *rest = args
    cmd = [exe, '--log-base', str(base / 'log'), verb, '--base-paths', 'src',
           '--build-base', str(base / 'build'), '--install-base', str(base / 'install'), *rest]
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=timeout_s, check=False)
    assert proc.returncode == 0, f'{cmd} failed:\n{proc.stdout}\n{proc.stderr}'
    return proc


@pytest.fixture(scope='module')
def install(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Return the install base of a ``colcon build --symlink-install`` of the workspace."""
    before = {name for name in COLCON_OUTPUTS if (ROOT / name).exists()}
    base = tmp_path_factory.mktemp('colcon_symlink')
    _colcon(base, 'build', '--symlink-install', timeout_s=BUILD_TIMEOUT_S)
    after = {name for name in COLCON_OUTPUTS if (ROOT / name).exists()}
    assert after == before, f'colcon wrote {sorted(after - before)} into the workspace'
    return base / 'install'


@pytest.mark.parametrize('pkg', sorted(EXECUTABLES))
def test_manifest_and_index_marker_installed(install: Path, pkg: str) -> None:
    assert (install / pkg / 'share' / pkg / 'package.xml').is_file()
    assert (install / pkg / 'share/ament_index/resource_index/packages' / pkg).is_file()


@pytest.mark.parametrize('pkg', sorted(EXECUTABLES))
def test_executables_in_lib_pkg(install: Path, pkg: str) -> None:
    """``ros2 run <pkg> <exe>`` finds executables in install/<pkg>/lib/<pkg>/."""
    lib = install / pkg / 'lib' / pkg
    found = {p.name for p in lib.iterdir()} if lib.is_dir() else set()
    assert found == EXECUTABLES[pkg]
    for name in found:
        assert os.access(lib / name, os.X_OK), f'{lib / name} is not executable'


def test_joint_sim_config_installed(install: Path) -> None:
    source = {p.name for p in (ROOT / 'src/joint_sim/joint_sim/config').glob('*.yaml')}
    installed = {p.name for p in (install / 'joint_sim/share/joint_sim/config').glob('*.yaml')}
    assert 'joint_params.yaml' in installed
    assert installed == source


def test_colcon_meta_sets_test_arguments(install: Path) -> None:
    """``colcon test`` of the symlinked build passes and takes its pytest args from colcon.meta."""
    base = install.parent
    _colcon(base, 'test', '--packages-select', 'joint_msgs_py', '--return-code-on-test-failure',
            timeout_s=TEST_TIMEOUT_S)
    meta = json.loads((ROOT / 'colcon.meta').read_text())['names']['joint_msgs_py']
    marker = "Testing package 'joint_msgs_py' with the following arguments: "
    log = (base / 'log/latest_test/logger_all.log').read_text()
    line = next(line for line in log.splitlines() if marker in line)
    package_args = ast.literal_eval(line.split(marker, 1)[1])
    assert package_args['python_testing'] == meta['python-testing']
    assert package_args['pytest_args'] == meta['pytest-args']


def test_config_is_package_data_in_a_copying_install(tmp_path: Path) -> None:
    """Without --symlink-install the YAML is found next to the installed (copied) modules."""
    _colcon(tmp_path, 'build', '--packages-up-to', 'joint_sim', timeout_s=BUILD_TIMEOUT_S)
    (site_packages,) = (tmp_path / 'install/joint_sim/lib').glob('python*/site-packages')
    probe = ("import importlib.resources as r; "
             "print(r.files('joint_sim').joinpath('config', 'joint_params.yaml'))")
    env = dict(os.environ, PYTHONPATH=str(site_packages))
    proc = subprocess.run([sys.executable, '-c', probe], env=env, capture_output=True, text=True,
                          timeout=IMPORT_TIMEOUT_S, check=True)
    resource = Path(proc.stdout.strip())
    assert resource.is_file()
    assert resource.is_relative_to(site_packages)
