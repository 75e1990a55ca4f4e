"""FDI on measured signals: limits, observers, parity, isolation, thresholds; nodes/: FDI node."""
from pathlib import Path as _Path

from joint_msgs_py.numba_cache import drop_stale as _drop_stale

_drop_stale(_Path(__file__).parent)
