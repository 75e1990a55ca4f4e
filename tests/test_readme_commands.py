"""Every command the READMEs show names an executable, launch file or file that exists.

The READMEs are where users copy commands from.  For each shell line in a fenced block of the
top README and the package READMEs: ``ros2 run PKG EXE`` needs EXE among PKG's console scripts,
``ros2 launch PKG FILE`` needs FILE in PKG's launch/ folder, a bare workspace console script must
exist, ``bash .ci/X`` needs the script, and a ``src/...`` path argument must exist.  Each tool
(non-node) console script shown also answers ``--help``.
"""
from __future__ import annotations

import importlib.metadata
from pathlib import Path
import re
import shlex
import subprocess
import sys

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ('joint_msgs_py', 'joint_sim', 'joint_faults', 'joint_fdi', 'joint_bringup')
READMES = [ROOT / 'README.md'] + [ROOT / 'src' / p / 'README.md' for p in PACKAGES]
#: ROS nodes: they take --ros-args, not --help
NODES = {'plant', 'sensors', 'controller', 'recorder', 'fdi', 'play', 'supervisor',
         'fault_manager'}
_FENCE = re.compile(r'^```[a-z]*\n(.*?)^```', re.M | re.S)


def _scripts() -> dict[str, str]:
    """Return console script -> package of the workspace's installed packages."""
    out = {}
    for pkg in PACKAGES:
        for ep in importlib.metadata.distribution(pkg).entry_points:
            if ep.group == 'console_scripts':
                out[ep.name] = pkg
    return out


SCRIPTS = _scripts()


def _commands() -> list[tuple[str, list[str]]]:
    """Return ``(where, argv)`` of every shell line of the READMEs' fenced blocks."""
    found = []
    for readme in READMES:
        text = readme.read_text()
        for block in _FENCE.findall(text):
            joined = block.replace('\\\n', ' ')
            for line in joined.splitlines():
                line = line.split(' #', 1)[0].strip()
                if not line or line.startswith(('#', '{', '|', '-', '<')):
                    continue
                try:
                    argv = shlex.split(line)
                except ValueError:
                    continue        # not a shell line (YAML or output)
                where = f'{readme.relative_to(ROOT)}: {line[:60]}'
                for part in ' '.join(argv).split(' && '):
                    found.append((where, part.split()))
    return found


COMMANDS = _commands()


def _check(argv: list[str]) -> str | None:
    """Return what is wrong with the command ``argv``, or None."""
    if argv[:2] == ['ros2', 'run']:
        pkg, exe = argv[2], argv[3]
        return None if SCRIPTS.get(exe) == pkg else f'{pkg} has no executable {exe}'
    if argv[:2] == ['ros2', 'launch']:
        pkg, name = argv[2], argv[3]
        return None if (ROOT / 'src' / pkg / 'launch' / name).is_file() else \
            f'{pkg} has no launch file {name}'
    exe = argv[0].removeprefix('.venv/bin/')
    if argv[0] == 'bash' and len(argv) > 1 and argv[1].startswith('.ci/'):
        return None if (ROOT / argv[1]).is_file() else f'no {argv[1]}'
    if exe in SCRIPTS:
        missing = [a for a in argv[1:] if a.startswith('src/') and not (ROOT / a).exists()]
        return f'missing {missing}' if missing else None
    return None


def test_the_readmes_show_commands():
    shown = {argv[0] if argv[0] != 'ros2' else ' '.join(argv[:2]) for _, argv in COMMANDS}
    assert {'ros2 run', 'ros2 launch', 'run_graph', 'replay', 'campaign'} <= shown


def test_every_command_names_what_exists():
    wrong = [f'{where}: {problem}' for where, argv in COMMANDS
             if (problem := _check(argv)) is not None]
    assert wrong == []


_DOTTED = re.compile(r'`((?:joint_msgs_py|joint_sim|joint_faults|joint_fdi|joint_bringup)'
                     r'(?:\.\w+)+)')


def _resolves(dotted: str) -> bool:
    """Return whether ``dotted`` names a module, or an attribute of one."""
    parts = dotted.split('.')
    for cut in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module('.'.join(parts[:cut]))
        except ImportError:
            continue
        for name in parts[cut:]:
            if not hasattr(obj, name):
                return False
            obj = getattr(obj, name)
        return True
    return False


def test_every_module_path_in_the_readmes_resolves():
    shown = sorted({m for readme in READMES for m in _DOTTED.findall(readme.read_text())})
    assert len(shown) > 5
    assert [m for m in shown if not _resolves(m)] == []
    assert not _resolves('joint_fdi.kernel') and not _resolves('joint_fdi.core.detector.Nope')


def test_a_renamed_executable_would_be_caught():
    assert _check(['ros2', 'run', 'joint_sim', 'run_graph']) == 'joint_sim has no executable ' \
        'run_graph'
    assert _check(['ros2', 'launch', 'joint_sim', 'joint_graph.launch.py']) is not None
    assert _check(['replay', 'src/joint_fdi/joint_fdi/config/nope.yaml']) is not None


SHOWN_TOOLS = sorted({argv[0].removeprefix('.venv/bin/') for _, argv in COMMANDS}
                     & (set(SCRIPTS) - NODES)
                     | {argv[3] for _, argv in COMMANDS if argv[:2] == ['ros2', 'run']}
                     - NODES)


@pytest.mark.parametrize('exe', SHOWN_TOOLS)
def test_shown_tools_answer_help(exe: str):
    path = Path(sys.executable).with_name(exe)
    proc = subprocess.run([str(path), '--help'], capture_output=True, text=True, timeout=120,
                          check=False)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert 'usage:' in proc.stdout
