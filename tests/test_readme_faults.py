"""README's fault table lists every kind of the catalogue (users copy the calls from there)."""
from pathlib import Path

from joint_faults.catalogue import KINDS


def test_readme_lists_every_fault_kind():
    text = (Path(__file__).resolve().parents[1] / 'README.md').read_text()
    missing = [k for k in KINDS if f'| `{k}` |' not in text]
    assert missing == []
