"""rosbag2 bags in MCAP storage: a crash-safe writer, one reader, and a repair tool (no rclpy).

Modules:

- :mod:`~joint_msgs_py.bag.writer`: :class:`BagWriter` (the crash-safe MCAP writer and the
  bag's metadata.yaml);
- :mod:`~joint_msgs_py.bag.reader`: :class:`BagReader` (MCAP with every chunk CRC-checked,
  truncated files up to the break, sqlite3 and split bags through rosbags' AnyReader; its
  chunks as :class:`RawChunk` for vectorized readers) and :func:`read_messages`;
- :mod:`~joint_msgs_py.bag.layout`: the bag folder, metadata.yaml, :func:`bag_info`,
  :func:`read_params`, :func:`new_bag_path` (a run's default folder), :func:`data_file_name`
  (``<bag>_0.mcap``), :func:`mcap_file` (the .mcap of a bag, whatever its name) and
  :func:`mcap_is_complete`, the one completeness check;
- :mod:`~joint_msgs_py.bag.stamps`: a message's sample time (header stamp) from its CDR bytes,
  the log time the recorder gives it;
- :mod:`~joint_msgs_py.bag.chunks`: MCAP chunks and records (CRC check, message indexes);
- :mod:`~joint_msgs_py.bag.reindex`: :func:`reindex` and the ``bag_reindex`` console script;
- :mod:`~joint_msgs_py.bag.definitions`, :mod:`~joint_msgs_py.bag.qos`: message definitions,
  CDR decoding and offered QoS profiles.
"""
from joint_msgs_py.bag.chunks import MESSAGE_DATA_OFFSET, ChunkInfo, RawChunk
from joint_msgs_py.bag.definitions import Decoder, message_definition
from joint_msgs_py.bag.layout import (
    BagError, BagInfo, bag_info, data_file_name, mcap_file, mcap_is_complete, new_bag_path,
    read_params,
)
from joint_msgs_py.bag.qos import qos_profiles
from joint_msgs_py.bag.reader import BagMessage, BagReader, ChannelInfo, read_messages
from joint_msgs_py.bag.reindex import LostChunk, ReindexResult, main, reindex
from joint_msgs_py.bag.stamps import SampleTimes, cdr_stamp, is_stamped
from joint_msgs_py.bag.writer import BagWriter

reindex_main = main

__all__ = ['MESSAGE_DATA_OFFSET', 'BagError', 'BagInfo', 'BagMessage', 'BagReader', 'BagWriter',
           'ChannelInfo', 'ChunkInfo', 'Decoder', 'LostChunk', 'RawChunk', 'ReindexResult',
           'SampleTimes', 'bag_info', 'cdr_stamp', 'data_file_name', 'is_stamped', 'main',
           'mcap_file', 'mcap_is_complete', 'message_definition', 'new_bag_path',
           'qos_profiles', 'read_messages', 'read_params', 'reindex', 'reindex_main']
