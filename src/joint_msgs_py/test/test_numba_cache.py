"""The numba cache guard: stale cache files go when a source changes, and only then."""
from __future__ import annotations

from joint_msgs_py.numba_cache import STAMP, drop_stale


def _package(tmp_path):
    pkg = tmp_path / 'pkg'
    (pkg / 'sub' / '__pycache__').mkdir(parents=True)
    (pkg / 'a.py').write_text('x = 1\n')
    (pkg / 'sub' / 'b.py').write_text('y = 2\n')
    return pkg


def _cache(pkg):
    files = [pkg / 'sub' / '__pycache__' / 'b.f-1.py311.nbi',
             pkg / 'sub' / '__pycache__' / 'b.f-1.py311.1.nbc']
    for f in files:
        f.write_bytes(b'compiled')
    return files


def test_a_changed_source_drops_every_cache_file_of_the_package(tmp_path) -> None:
    pkg = _package(tmp_path)
    assert drop_stale(pkg)                      # no stamp yet: the cache is of unknown sources
    assert (pkg / '__pycache__' / STAMP).is_file()
    files = _cache(pkg)
    assert not drop_stale(pkg)                  # same sources: kept
    assert all(f.exists() for f in files)
    (pkg / 'a.py').write_text('x = 3\n')        # another file than the cached one's
    assert drop_stale(pkg)
    assert not any(f.exists() for f in files)
    assert not drop_stale(pkg)


def test_a_package_whose_stamp_cannot_be_written_is_left_alone(tmp_path) -> None:
    pkg = _package(tmp_path)
    files = _cache(pkg)
    (pkg / '__pycache__').write_text('not a folder')     # the stamp cannot be written
    assert not drop_stale(pkg)
    assert all(f.exists() for f in files)
