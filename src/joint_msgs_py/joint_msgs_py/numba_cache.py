"""Numba's on-disk cache kept consistent with the package's sources.

The compiled kernels use ``numba.njit(cache=True)``: the machine code lives in the package's
``__pycache__`` folders (``*.nbi``, ``*.nbc``) and is reused across processes (the campaign's
workers, every node start).  Numba invalidates a cached function only when *its own* file
changes.  A kernel that calls a function of another file (the FDI's tolerance propagation
calls the residual kernel; the plant's step calls the mechanics) keeps the machine code of the
old callee after that file was edited -- silently, and the results differ from the sources.

:func:`drop_stale` hashes every source file of a package and, when the hash differs from the
one stored beside the cache, deletes the package's cache files before any kernel is imported.
It costs a few milliseconds per process; a read-only install (nothing to write) is left as it
is.
"""
from __future__ import annotations

import hashlib
import os
from pathlib import Path

STAMP = '.numba-sources'


def _sources_hash(root: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(root.rglob('*.py')):
        if '__pycache__' in p.parts:
            continue
        h.update(str(p.relative_to(root)).encode())
        h.update(p.read_bytes())
    return h.hexdigest()


def drop_stale(package_dir: str | os.PathLike) -> bool:
    """Delete the package's numba cache when its sources changed; True if it did."""
    root = Path(package_dir)
    stamp = root / '__pycache__' / STAMP
    try:
        digest = _sources_hash(root)
        if stamp.is_file() and stamp.read_text() == digest:
            return False
        stamp.parent.mkdir(exist_ok=True)
        tmp = stamp.with_name(f'{STAMP}.{os.getpid()}')
        tmp.write_text(digest)              # writable? (else nothing is touched)
    except OSError:                         # a read-only install: numba's own rules apply
        return False
    for p in list(root.rglob('*.nbi')) + list(root.rglob('*.nbc')):
        try:
            p.unlink()
        except FileNotFoundError:           # another process was first
            pass
        except OSError:
            break
    os.replace(tmp, stamp)
    return True
