"""A bag on disk: the rosbag2 folder, its metadata.yaml, its storage files, and completeness.

A bag is a folder ``<name>/`` holding ``metadata.yaml`` and its storage file(s): the writer names
its file ``<name>_0.mcap`` (:func:`data_file_name`, rosbag2's name); the readers take whatever
``relative_file_paths`` lists (older bags of this workspace: ``<name>.mcap``; other tools:
anything, sqlite3 ``.db3`` too) and also a bare ``.mcap`` file.  :func:`mcap_file` is the one
way to the ``.mcap`` file of a bag folder.  :func:`mcap_is_complete` is
the one test of whether an MCAP file was closed by its writer (it ends in a footer record and
the magic), used by every reader and by :func:`joint_msgs_py.bag.reindex`.
"""
from __future__ import annotations

from dataclasses import dataclass
import os
from pathlib import Path
import time
from typing import Any

from rosbags.rosbag2 import Reader, ReaderError
import yaml

__all__ = ['BAG_VERSION', 'MCAP_MAGIC', 'PARAMS_FILE', 'BagError', 'BagInfo', 'BagLocation',
           'bag_info', 'data_file_name', 'find_mcap', 'load_metadata', 'locate_bag',
           'mcap_file', 'mcap_is_complete',
           'new_bag_path', 'read_metadata', 'read_params', 'require_folder']

BAG_VERSION = 9
STORAGE_ID = 'mcap'
ROS_DISTRO = 'jazzy'
PARAMS_FILE = 'params.yaml'
METADATA_FILE = 'metadata.yaml'
MCAP_MAGIC = b'\x89MCAP0\r\n'
#: a footer record's opcode (0x02) and record length (20, u64 little-endian)
_FOOTER_HEAD = b'\x02\x14' + b'\x00' * 7
_FOOTER_BYTES = len(_FOOTER_HEAD) + 20 + len(MCAP_MAGIC)
_HEADER_MIN_BYTES = len(MCAP_MAGIC) + 9


class BagError(RuntimeError):
    """A bag cannot be written, read or repaired; the message names the path and the problem.

    ``partial`` is True when reading broke off after ``messages_read`` messages had been
    delivered (a truncated or corrupt bag); everything before the break was good.
    """

    def __init__(self, message: str, *, partial: bool = False, messages_read: int = 0) -> None:
        super().__init__(message)
        self.partial = partial
        self.messages_read = messages_read


def data_file_name(bag_name: str) -> str:
    """The data file name a writer gives the bag folder ``bag_name``: ``<bag_name>_0.mcap``.

    rosbag2's name for a bag's first file; ``ros2 bag reindex`` looks for ``<bag_name>_<n>.mcap``.
    """
    return f'{bag_name}_0.mcap'


def new_bag_path(tag: str, root: str | os.PathLike[str] = 'bags', now: float | None = None,
                 pid: int | None = None) -> Path:
    """A bag folder no other run uses: ``<root>/<YYYYmmdd_HHMMSS>_<pid>_<tag>``.

    The process id keeps two runs started in the same second apart (two launches, a run and
    a test); a folder of that name that exists already (a reused process id) gets ``_2``,
    ``_3``, ...  Nothing is created: the recorder makes the folder.
    """
    stamp = time.strftime('%Y%m%d_%H%M%S', time.localtime(now))
    base = Path(root) / f'{stamp}_{os.getpid() if pid is None else pid}_{tag}'
    path, n = base, 1
    while path.exists():
        n += 1
        path = base.with_name(f'{base.name}_{n}')
    return path


def mcap_is_complete(file: Path) -> bool:
    """Whether ``file`` starts with the MCAP magic and ends with a footer record and the magic.

    A writer that was killed leaves no footer; a file cut anywhere fails the test too.
    """
    size = file.stat().st_size
    if size < _HEADER_MIN_BYTES + _FOOTER_BYTES:
        return False
    with file.open('rb') as f:
        head = f.read(len(MCAP_MAGIC))
        f.seek(-_FOOTER_BYTES, os.SEEK_END)
        tail = f.read(_FOOTER_BYTES)
    return (head == MCAP_MAGIC and tail[-len(MCAP_MAGIC):] == MCAP_MAGIC
            and tail[:len(_FOOTER_HEAD)] == _FOOTER_HEAD)


def require_folder(path: str | os.PathLike[str]) -> Path:
    """``path`` as a Path; :class:`BagError` if it is not an existing folder."""
    path = Path(path)
    if not path.is_dir():
        raise BagError(f'{path}: no such bag folder')
    return path


def read_metadata(folder: Path) -> dict[str, Any]:
    """The ``rosbag2_bagfile_information`` of ``folder/metadata.yaml``, its structure checked."""
    meta_path = folder / METADATA_FILE
    if not meta_path.is_file():
        hint = (' (it has .mcap data: run `bag_reindex` on it)'
                if any(folder.glob('*.mcap')) else '')
        raise BagError(f'{folder}: not a rosbag2 bag, no metadata.yaml{hint}')
    try:
        info = yaml.safe_load(meta_path.read_text())['rosbag2_bagfile_information']
        int(info['version'])
        storage = info['storage_identifier']
        files = [str(f) for f in info['relative_file_paths']]
        if not isinstance(info['topics_with_message_count'], list):
            raise TypeError('topics_with_message_count is not a list')
    except (OSError, UnicodeDecodeError, yaml.YAMLError, KeyError, TypeError, ValueError) as err:
        raise BagError(f'{meta_path}: corrupt rosbag2 metadata ({type(err).__name__}: {err}); '
                       'run `bag_reindex` to rebuild it') from err
    if storage not in ('mcap', 'sqlite3') or not files:
        raise BagError(f'{meta_path}: unsupported metadata (storage {storage!r}, files {files})')
    return info


def storage_files(folder: Path, info: dict[str, Any]) -> list[Path]:
    """The storage files ``metadata.yaml`` lists; :class:`BagError` if one is missing."""
    files = [folder / Path(str(name)).name for name in info['relative_file_paths']]
    for file in files:
        if not file.is_file():
            raise BagError(f'{folder}: storage file {file.name} listed in metadata.yaml is '
                           'missing')
    return files


def load_metadata(folder: Path) -> dict[str, Any]:
    """Metadata of a bag that the strict readers accept: supported and every MCAP complete."""
    info = read_metadata(folder)
    version = int(info['version'])
    if version > BAG_VERSION:
        raise BagError(f'{folder / METADATA_FILE}: unsupported metadata (version {version}, '
                       f'storage {info["storage_identifier"]!r})')
    for file in storage_files(folder, info):
        if info['storage_identifier'] == 'mcap' and not mcap_is_complete(file):
            raise BagError(f'{file}: truncated MCAP (no summary/footer: the writer did not close '
                           f'it, e.g. it was killed); repair it with `bag_reindex {folder}`')
    return info


@dataclass(frozen=True)
class BagLocation:
    """Where a bag's data is: its rosbag2 folder (None for a bare .mcap) and storage files."""

    folder: Path | None
    files: tuple[Path, ...]


def locate_bag(path: str | os.PathLike[str]) -> BagLocation:
    """The bag of ``path``: a bag folder, its ``.mcap``/``.db3`` file, or a bare ``.mcap`` file."""
    path = Path(path)
    if not path.exists():
        raise BagError(f'{path}: no such bag (want a bag folder, an .mcap or a .db3 file)')
    if path.is_dir():
        if (path / METADATA_FILE).is_file():
            return _folder(path)
        mcaps = sorted(path.glob('*.mcap'))
        if len(mcaps) == 1:
            return BagLocation(None, (mcaps[0],))
        raise BagError(f'{path}: not a rosbag2 bag (no metadata.yaml and {len(mcaps)} .mcap '
                       'files)')
    has_metadata = (path.parent / METADATA_FILE).is_file()
    if path.suffix == '.mcap':
        return _folder(path.parent) if has_metadata else BagLocation(None, (path,))
    if path.suffix == '.db3':
        if has_metadata:
            return _folder(path.parent)
        raise BagError(f'{path}: a sqlite3 bag needs its folder with metadata.yaml')
    raise BagError(f'{path}: not a bag (want a bag folder, an .mcap or a .db3 file)')


def _folder(folder: Path) -> BagLocation:
    return BagLocation(folder, tuple(storage_files(folder, read_metadata(folder))))


def mcap_file(path: str | os.PathLike[str]) -> Path:
    """The one ``.mcap`` file of a bag (a folder, or the file itself); :class:`BagError` if none.

    From metadata.yaml when the folder has one (any name it lists), else the folder's only
    ``.mcap`` file (a bag whose metadata.yaml was lost, or a folder holding one MCAP file).
    """
    location = locate_bag(path)
    mcaps = [f for f in location.files if f.suffix == '.mcap']
    if len(location.files) != 1 or not mcaps:
        raise BagError(f'{path}: not a one-file MCAP bag (its files: '
                       f'{[f.name for f in location.files]})')
    return mcaps[0]


def find_mcap(folder: Path) -> Path:
    """The one ``.mcap`` file of a bag folder (from metadata.yaml, or the folder if it is bad)."""
    try:
        info = yaml.safe_load((folder / METADATA_FILE).read_text())['rosbag2_bagfile_information']
        files = [folder / Path(str(f)).name for f in info['relative_file_paths']]
        if info.get('storage_identifier') == 'sqlite3':
            raise BagError(f'{folder}: reindex repairs MCAP bags only (this one is sqlite3)')
    except (OSError, UnicodeDecodeError, yaml.YAMLError, KeyError, TypeError):
        files = sorted(folder.glob('*.mcap'))
    files = [f for f in files if f.is_file()]
    if len(files) != 1:
        raise BagError(f'{folder}: expected one .mcap file to reindex, found '
                       f'{[f.name for f in files]}')
    return files[0]


@dataclass(frozen=True)
class BagInfo:
    """What a bag holds, from its metadata.yaml."""

    path: Path
    storage: str
    topics: dict[str, tuple[str, int]]   # topic -> (message type, message count)
    message_count: int
    start_ns: int
    duration_ns: int

    @property
    def duration_s(self) -> float:
        """Time from the first to the last message (s)."""
        return self.duration_ns * 1e-9


def bag_info(path: str | os.PathLike[str]) -> BagInfo:
    """Topics (type, count), message count, start and duration of a rosbag2 bag."""
    path = require_folder(path)
    info = load_metadata(path)
    try:
        reader = Reader(path)
    except (ReaderError, OSError) as err:
        raise BagError(f'{path}: {err}') from err
    topics = {name: (t.msgtype or '', t.msgcount) for name, t in reader.topics.items()}
    return BagInfo(path, info['storage_identifier'], topics, int(info['message_count']),
                   int(info['starting_time']['nanoseconds_since_epoch']),
                   int(info['duration']['nanoseconds']))


def read_params(path: str | os.PathLike[str]) -> str | None:
    """The run's parameter file stored with the bag (YAML text), or None if it has none."""
    params = require_folder(path) / PARAMS_FILE
    return params.read_text(encoding='utf-8') if params.is_file() else None
