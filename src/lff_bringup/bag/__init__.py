"""rosbag2 bags of lff runs: writing, reading, checking and recovering them (ROS-free), the recorder node
(:mod:`~lff_bringup.bag.recorder_node`), ``lff-bag`` (:mod:`~lff_bringup.bag.cli`) and ``lff-analyze``
(:mod:`~lff_bringup.bag.analyze`, which uses :mod:`lff_bringup.offline` for the metrics and plots).

The ROS-free bag library, one module per concern (each says why it is hand-written rather than taken
from the pinned ``rosbags``; the numbers come from ``benchmarks/bench_bag_writer.py`` and
``benchmarks/bench_bag_read.py``):

- :mod:`~lff_bringup.bag.metadata`: :class:`BagError`, QoS in the v9 spelling, message definitions and
  RIHS01 hashes (:class:`MessageDefinitionSource`), ``metadata.yaml`` v9 (build, read, write, problems);
- :mod:`~lff_bringup.bag.writer`: :class:`BagWriter` (MCAP via the ``mcap`` writer, flushed every
  ``flush_period_s`` so a ``kill -9`` loses at most about that);
- :mod:`~lff_bringup.bag.mcap_files`: low-level MCAP access the others share (package-internal);
- :mod:`~lff_bringup.bag.check`: :func:`check_bag`, :func:`bag_info`, :func:`format_info`;
- :mod:`~lff_bringup.bag.recovery`: :func:`recover`, :class:`RecoveryReport`;
- :mod:`~lff_bringup.bag.reader`: the columnar CDR reader :class:`BagReader`, :func:`read_bag`.

The public API is re-exported here: ``from lff_bringup.bag import BagWriter, BagReader, BagError, ...``.
"""

from lff_bringup.bag.check import bag_info, check_bag, format_info
from lff_bringup.bag.metadata import (
    FILE_KEYS,
    METADATA_V9_KEYS,
    METADATA_VERSION,
    QOS_KEYS,
    ROS_DISTRO,
    SERIALIZATION_FORMAT,
    STORAGE_ID,
    TOPIC_METADATA_KEYS,
    BagError,
    MessageDefinitionSource,
    TopicRecord,
    build_metadata,
    metadata_problems,
    qos_dict,
    qos_yaml,
    read_metadata_yaml,
    write_metadata_yaml,
)
from lff_bringup.bag.reader import BagReader, RawMessages, read_bag
from lff_bringup.bag.recovery import RecoveryReport, recover
from lff_bringup.bag.writer import BagWriter

__all__ = [
    "BagError",
    "METADATA_VERSION",
    "METADATA_V9_KEYS",
    "TOPIC_METADATA_KEYS",
    "QOS_KEYS",
    "FILE_KEYS",
    "ROS_DISTRO",
    "SERIALIZATION_FORMAT",
    "STORAGE_ID",
    "qos_dict",
    "qos_yaml",
    "MessageDefinitionSource",
    "TopicRecord",
    "build_metadata",
    "write_metadata_yaml",
    "read_metadata_yaml",
    "metadata_problems",
    "BagWriter",
    "check_bag",
    "bag_info",
    "format_info",
    "RecoveryReport",
    "recover",
    "BagReader",
    "RawMessages",
    "read_bag",
]
