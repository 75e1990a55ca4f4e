"""Every console script of the workspace answers ``--help``: usage on stdout, exit 0.

A node executable prints its ROS arguments and what it does instead of starting the node; a
tool prints its argparse usage.  No traceback (a bare ``%`` in a help string made one).
"""
from __future__ import annotations

from importlib.metadata import distributions
from pathlib import Path
import subprocess
import sys

import pytest

PACKAGES = ('joint_msgs_py', 'joint_sim', 'joint_faults', 'joint_fdi', 'joint_bringup')


def _scripts() -> list[str]:
    out = set()
    for dist in distributions():
        name = (dist.metadata['Name'] or '').replace('-', '_')
        if name in PACKAGES:
            out |= {ep.name for ep in dist.entry_points if ep.group == 'console_scripts'}
    return sorted(out)


SCRIPTS = _scripts()


def test_every_package_has_console_scripts():
    assert len(SCRIPTS) >= 25 and {'plant', 'fdi', 'run_graph', 'replay'} <= set(SCRIPTS)


@pytest.mark.parametrize('script', SCRIPTS)
def test_help(script):
    exe = Path(sys.executable).parent / script
    proc = subprocess.run([str(exe), '--help'], capture_output=True, text=True, timeout=120,
                          stdin=subprocess.DEVNULL)
    text = proc.stdout + proc.stderr
    assert proc.returncode == 0, text[-2000:]
    assert 'usage' in proc.stdout.lower(), text[-2000:]
    assert 'Traceback' not in text, text[-2000:]
