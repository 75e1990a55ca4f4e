"""The workspace is lint clean: ``ruff check`` with the workspace's ruff.toml.

ruff.toml at the workspace root selects pycodestyle, pyflakes, import order, bugbear, pyupgrade,
McCabe complexity (at most 15), statements per function (at most 60) and the pep257 docstring
checks; this test runs it over every package and test, as ament_flake8's test does per package.
"""
from __future__ import annotations

from pathlib import Path
import shutil
import subprocess
import sys

ROOT = Path(__file__).resolve().parents[1]


def _ruff() -> str:
    exe = shutil.which('ruff') or str(Path(sys.executable).with_name('ruff'))
    assert Path(exe).is_file(), 'ruff is not installed (requirements.txt pins it)'
    return exe


def test_workspace_is_lint_clean() -> None:
    proc = subprocess.run([_ruff(), 'check', '--no-cache', '--output-format', 'concise',
                           'src', 'tests'], cwd=ROOT, capture_output=True, text=True,
                          timeout=120, check=False)
    assert proc.returncode == 0, f'ruff check found problems:\n{proc.stdout}{proc.stderr}'


def test_the_linter_sees_a_violation(tmp_path: Path) -> None:
    """The configuration is read and enforced: an over-complex function fails the check."""
    branches = '\n'.join(f'    if x == {i}:\n        return {i}' for i in range(17))
    bad = tmp_path / 'bad.py'
    bad.write_text(f'"""A module."""\n\n\ndef f(x):\n{branches}\n    return -1\n')
    proc = subprocess.run([_ruff(), 'check', '--no-cache', '--config', str(ROOT / 'ruff.toml'),
                           '--output-format', 'concise', str(bad)], capture_output=True,
                          text=True, timeout=60, check=False)
    assert proc.returncode == 1 and 'C901' in proc.stdout, proc.stdout
