"""Message types of a bag: definitions for the writer, CDR decoding for the readers (no rclpy).

:func:`message_definition` gives the ``ros2msg`` text and type hash a writer stores per schema;
:class:`Decoder` turns the CDR bytes of a message back into a message object.
"""
from __future__ import annotations

import importlib
import os
from pathlib import Path
import re
import sys
from typing import Any

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.base import TypesysError

from joint_msgs_py.bag.layout import BagError

__all__ = ['Decoder', 'message_definition']

_UNKNOWN_TYPE = re.compile(r"Type '([^']+)' is unknown")
_TYPE_NAME = re.compile(r'[A-Za-z_][\w]*/msg/[A-Za-z_]\w*')


def _ament_msg_file(msgtype: str) -> Path | None:
    pkg, _, name = msgtype.partition('/msg/')
    for prefix in os.environ.get('AMENT_PREFIX_PATH', sys.prefix).split(os.pathsep):
        candidate = Path(prefix, 'share', pkg, 'msg', f'{name}.msg')
        if prefix and candidate.is_file():
            return candidate
    return None


def message_definition(msgtype: str, typestore: Any = None) -> tuple[str, str]:
    """Full ``ros2msg`` definition text and RIHS01 type hash of ``msgtype`` ('pkg/msg/Type').

    Looks in rosbags' Jazzy type store first, then for ``share/<pkg>/msg/<Type>.msg`` files under
    ``AMENT_PREFIX_PATH`` (for types the store lacks, and their dependencies).
    """
    if not _TYPE_NAME.fullmatch(msgtype):
        raise BagError(f"message type {msgtype!r} is not of the form 'pkg/msg/Type'")
    store = typestore if typestore is not None else get_typestore(Stores.ROS2_JAZZY)
    for _ in range(100):
        try:
            text, _ = store.generate_msgdef(msgtype, ros_version=2)
            return text, store.hash_rihs01(msgtype)
        except TypesysError as err:
            match = _UNKNOWN_TYPE.search(str(err))
            missing = match.group(1) if match else msgtype
            path = _ament_msg_file(missing)
            if path is None:
                raise BagError(f'unknown message type {missing!r} (needed for {msgtype!r}): '
                               'not in the rosbags Jazzy type store nor under '
                               'AMENT_PREFIX_PATH') from err
            store.register(get_types_from_msg(path.read_text(), missing))
    raise BagError(f'message type {msgtype!r}: dependency resolution did not converge')


class Decoder:
    """CDR bytes -> message: rosbags' typestore (with the bag's definitions), else rclpy's class.

    Both give the same field values (CDR float64 either way); rosbags is about twice as fast.
    Trailing padding bytes are accepted: rosbags' ``deserialize_cdr`` asserts on them, but
    rclpy's ``serialize_message`` (Fast DDS) can return a few more bytes than the message uses.
    """

    def __init__(self, typestore: Any = None) -> None:
        self.store = typestore if typestore is not None else get_typestore(Stores.ROS2_JAZZY)
        self._cls: dict[str, Any] = {}

    def register(self, msgtype: str, msgdef: str) -> None:
        """Make ``msgtype`` known from its ros2msg definition text (if the store lacks it)."""
        if msgtype in self.store.fielddefs:
            return
        try:
            self.store.register(get_types_from_msg(msgdef, msgtype))
        except Exception:       # any failure: then rclpy's class, or the decode error
            pass

    def __call__(self, raw: bytes, msgtype: str) -> Any:
        """The message of type ``msgtype`` ('pkg/msg/Type') serialized in ``raw``."""
        if msgtype in self.store.fielddefs:
            msgdef = self.store.get_msgdef(msgtype)
            func = msgdef.deserialize_cdr_le if raw[1] else msgdef.deserialize_cdr_be
            msg, pos = func(memoryview(raw)[4:], 0, msgdef.cls, self.store)
            if pos + 4 > len(raw):
                raise ValueError(f'message needs {pos + 4} bytes, has {len(raw)}')
            return msg
        if msgtype not in self._cls:
            pkg, kind, name = msgtype.split('/')
            self._cls[msgtype] = getattr(importlib.import_module(f'{pkg}.{kind}'), name)
        from rclpy.serialization import deserialize_message
        return deserialize_message(bytes(raw), self._cls[msgtype])
