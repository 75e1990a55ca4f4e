"""Checks that a directory is a complete, installable ament_python package.

Every package's ``test/test_package.py`` is two lines that hand its own directory to
:func:`package_tests` and put the returned test functions in its namespace, the way ament_lint's
``test_flake8.py`` files call a shared checker: the checks live once, here.
"""

from __future__ import annotations

from collections.abc import Callable
import configparser
import contextlib
from distutils.core import run_setup  # noqa: E402,I001
import importlib
from pathlib import Path
import warnings

from catkin_pkg.package import Package, parse_package
import pytest
from setuptools import Distribution  # also puts setuptools' distutils in place for the next line

# rosdep keys whose Python module is not the key without its 'python3-' prefix
MODULE_OF_ROSDEP_KEY = {'python3-yaml': 'yaml'}
# needed only by launch files, for users with a ROS 2 install; no PyPI wheel exists
ROS_INSTALL_ONLY = {'launch', 'launch_ros'}


def _module_of(key: str) -> str:
    """Return the Python module name of the rosdep key or workspace package ``key``."""
    return MODULE_OF_ROSDEP_KEY.get(key, key.removeprefix('python3-'))


def package_tests(pkg_dir: Path) -> dict[str, Callable]:
    """Return the package checks of the package in ``pkg_dir`` as pytest test functions."""
    PKG_DIR = pkg_dir  # noqa: N806 -- the name the checks below read
    MANIFEST: Package = parse_package(str(PKG_DIR))  # noqa: N806 -- raises InvalidPackage

    @pytest.fixture(scope='module')
    def dist() -> Distribution:
        """Return the package's setup.py evaluated up to (not including) any setup command."""
        with contextlib.chdir(PKG_DIR), warnings.catch_warnings():
            warnings.simplefilter('ignore')
            return run_setup('setup.py', script_args=[], stop_after='init')

    def test_manifest_is_format_3_ament_python() -> None:
        assert MANIFEST.package_format == 3
        assert MANIFEST.get_build_type() == 'ament_python'
        assert MANIFEST.name == PKG_DIR.name
        assert MANIFEST.licenses == ['Apache-2.0']
        assert len(MANIFEST.description) > 40 and 'TODO' not in MANIFEST.description
        assert MANIFEST.maintainers and all(m.email for m in MANIFEST.maintainers)
        assert 'python3-pytest' in {d.name for d in MANIFEST.test_depends}

    def test_setup_py_matches_manifest(dist: Distribution) -> None:
        assert dist.get_name() == MANIFEST.name
        assert dist.get_version() == MANIFEST.version
        assert dist.get_license() == MANIFEST.licenses[0]
        assert MANIFEST.name in dist.packages

    def test_setup_py_installs_marker_and_manifest(dist: Distribution) -> None:
        name = MANIFEST.name
        data_files = {dest: list(files) for dest, files in dist.data_files}
        assert data_files.get('share/ament_index/resource_index/packages') == [f'resource/{name}']
        assert 'package.xml' in data_files.get(f'share/{name}', [])
        assert (PKG_DIR / 'resource' / name).is_file()
        for files in data_files.values():
            for file in files:
                assert (PKG_DIR / file).is_file(), f'{file} is listed in data_files but missing'

    def test_config_yaml_is_data_file_and_package_data(dist: Distribution) -> None:
        """Every ``<pkg>/config/*.yaml`` goes to share/<pkg>/config and ships as package data."""
        name = MANIFEST.name
        sources = sorted(p.relative_to(PKG_DIR).as_posix()
                         for p in (PKG_DIR / name / 'config').glob('*.yaml'))
        if not sources:
            pytest.skip(f'{name} has no config/*.yaml')
        data_files = {dest: sorted(files) for dest, files in dist.data_files}
        assert data_files.get(f'share/{name}/config') == sources
        assert 'config/*.yaml' in (dist.package_data or {}).get(name, [])

    def test_scripts_go_to_lib_pkg() -> None:
        """``ros2 run <pkg> <exe>`` looks for executables in lib/<pkg>."""
        cfg = configparser.ConfigParser()
        assert cfg.read(PKG_DIR / 'setup.cfg')
        expected = f'$base/lib/{MANIFEST.name}'
        assert cfg.get('develop', 'script_dir') == expected
        assert cfg.get('install', 'install_scripts') == expected

    def test_console_scripts_point_at_modules_of_this_package(dist: Distribution) -> None:
        """Each ``exe = pkg.module:main`` names a module file of this package (not imported)."""
        for entry in (dist.entry_points or {}).get('console_scripts', []):
            exe, target = (part.strip() for part in entry.split('='))
            module, _, func = target.partition(':')
            assert exe and func == 'main', entry
            assert module.split('.')[0] == MANIFEST.name, entry
            path = PKG_DIR.joinpath(*module.split('.'))
            assert path.with_suffix('.py').is_file() or (path / '__init__.py').is_file(), entry

    @pytest.mark.parametrize('key', [d.name for d in MANIFEST.exec_depends])
    def test_exec_depend_imports(key: str) -> None:
        if key in ROS_INSTALL_ONLY:
            pytest.skip(f'{key} comes with a ROS 2 install (used by launch/*.launch.py only)')
        importlib.import_module(_module_of(key))

    return {name: obj for name, obj in locals().items()
            if name.startswith('test_') or name == 'dist'}
