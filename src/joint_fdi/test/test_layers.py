"""The layer contract of joint_fdi, derived from its subpackages.

Every module lives in a layer subpackage (``joint_fdi/<layer>/``).  A layer imports only from
itself and from the layers before it in :data:`ORDER`; the layers that run on a real joint never
import the simulation or the fault catalogue, and ``core`` never imports rclpy.  The layers are
read from the package on disk: a new subpackage fails :func:`test_every_subpackage_is_a_layer`
until it is given its place here.
"""
from __future__ import annotations

import ast
from pathlib import Path
import shutil
import subprocess
import sys

import pytest

PKG = Path(__file__).resolve().parents[1] / 'joint_fdi'
#: the layers, lowest first: a layer may import itself and the layers before it
ORDER = ('core', 'online', 'io', 'offline', 'nodes', 'evaluation', 'bench')
#: what each layer must never import (top-level package names), directly or through others
FORBIDDEN = {
    'core': {'joint_sim', 'joint_faults', 'joint_bringup', 'rclpy'},
    'online': {'joint_sim', 'joint_faults', 'joint_bringup'},
    'io': {'joint_sim', 'joint_faults', 'joint_bringup'},
    'offline': {'joint_sim', 'joint_faults', 'joint_bringup'},
    'nodes': {'joint_sim', 'joint_faults', 'joint_bringup'},
    'evaluation': {'joint_bringup'},
    'bench': {'joint_bringup'},
}
#: a layer may import the layers before it in ORDER, except these pairs (runtime never needs
#: the evaluation's scoring, and the nodes never depend on offline tools)
NOT_ALLOWED = {('nodes', 'offline')}


def layers_of(pkg: Path) -> list[str]:
    """Return the layer subpackages of the package directory ``pkg``."""
    return sorted(p.parent.name for p in pkg.glob('*/__init__.py'))


def _imports(path: Path, name: str) -> list[tuple[int, str]]:
    """Return ``(line, module)`` of every import in ``path`` at any depth; ``name``: the package."""
    tree = ast.parse(path.read_text(), filename=str(path))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.append((node.lineno, node.module))
            if node.module == name:
                found += [(node.lineno, f'{node.module}.{a.name}') for a in node.names]
    return found


def layer_violations(pkg: Path) -> list[str]:
    """Return every breach of the layer contract by the modules below ``pkg``, as text."""
    name = pkg.name
    out = [f'{p.relative_to(pkg)}: module outside a layer subpackage'
           for p in sorted(pkg.glob('*.py')) if p.name != '__init__.py']
    for layer in layers_of(pkg):
        if layer not in ORDER:
            out.append(f'{layer}/: subpackage without a place in the layer order')
            continue
        allowed = {lay for lay in ORDER[:ORDER.index(layer) + 1]
                   if (layer, lay) not in NOT_ALLOWED}
        for path in sorted((pkg / layer).rglob('*.py')):
            where = path.relative_to(pkg)
            for line, module in _imports(path, name):
                parts = module.split('.')
                if parts[0] in FORBIDDEN[layer]:
                    out.append(f'{where}:{line}: layer {layer} imports {module}')
                elif parts[0] == name and len(parts) > 1 and parts[1] not in allowed:
                    out.append(f'{where}:{line}: layer {layer} imports the later layer '
                               f'{parts[1]} ({module})')
    return out


def test_every_subpackage_is_a_layer():
    assert set(layers_of(PKG)) == set(ORDER)
    assert set(FORBIDDEN) == set(ORDER)


def test_the_tree_keeps_the_layer_contract():
    assert layer_violations(PKG) == []


@pytest.fixture
def tree_copy(tmp_path: Path) -> Path:
    """Return a copy of the joint_fdi package directory to break on purpose."""
    copy = tmp_path / 'joint_fdi'
    shutil.copytree(PKG, copy, ignore=shutil.ignore_patterns('__pycache__'))
    assert layer_violations(copy) == []
    return copy


def _append(path: Path, text: str) -> None:
    path.write_text(path.read_text() + text)


def test_a_core_module_importing_the_plant_is_caught(tree_copy: Path):
    _append(tree_copy / 'core' / 'signals.py', '\n\ndef _peek():\n    import joint_sim.plant\n')
    (found,) = layer_violations(tree_copy)
    assert found.startswith('core/signals.py:') and 'layer core imports joint_sim.plant' in found


def test_core_importing_rclpy_or_a_later_layer_is_caught(tree_copy: Path):
    _append(tree_copy / 'core' / 'isolation.py', '\nfrom rclpy.node import Node\n')
    _append(tree_copy / 'core' / 'thresholds.py', '\nfrom joint_fdi import evaluation\n')
    found = layer_violations(tree_copy)
    assert len(found) == 2
    assert 'core/isolation.py' in found[0] and 'imports rclpy.node' in found[0]
    assert 'core/thresholds.py' in found[1] and 'later layer evaluation' in found[1]


def test_a_stray_module_and_an_unplaced_subpackage_are_caught(tree_copy: Path):
    (tree_copy / 'helpers.py').write_text('')
    (tree_copy / 'misc').mkdir()
    (tree_copy / 'misc' / '__init__.py').write_text('')
    assert layer_violations(tree_copy) == [
        'helpers.py: module outside a layer subpackage',
        'misc/: subpackage without a place in the layer order']


def test_runtime_layers_load_neither_plant_nor_faults():
    """Importing every module of core, online, io, offline and nodes loads no forbidden package."""
    modules = [f'joint_fdi.{p.relative_to(PKG).with_suffix("").as_posix().replace("/", ".")}'
               for layer in ('core', 'online', 'io', 'offline', 'nodes')
               for p in sorted((PKG / layer).rglob('*.py')) if p.name != '__init__.py']
    probe = ('import importlib, sys\n'
             f'core = [m for m in {modules!r} if m.startswith("joint_fdi.core.")]\n'
             'for m in core: importlib.import_module(m)\n'
             'print(",".join(sorted({n.split(".")[0] for n in sys.modules} & '
             '{"rclpy", "joint_sim", "joint_faults"})))\n'
             f'for m in {modules!r}: importlib.import_module(m)\n'
             'print(",".join(sorted({n.split(".")[0] for n in sys.modules} & '
             '{"joint_sim", "joint_faults", "joint_bringup"})))\n')
    proc = subprocess.run([sys.executable, '-c', probe], capture_output=True, text=True,
                          timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    core_loaded, runtime_loaded = proc.stdout.splitlines()[-2:]
    assert core_loaded == ''
    assert runtime_loaded == ''
