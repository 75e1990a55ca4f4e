"""The fault table of joint_faults' README lists every catalogue kind (users copy calls from it)."""
from pathlib import Path

from joint_faults.catalogue import KINDS


def test_readme_lists_every_fault_kind():
    text = (Path(__file__).resolve().parents[1] / 'src/joint_faults/README.md').read_text()
    missing = [k for k in KINDS if f'| `{k}` |' not in text]
    assert missing == []
