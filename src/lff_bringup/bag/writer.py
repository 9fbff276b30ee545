"""The bag writer: :class:`BagWriter` writes one rosbag2 (Jazzy, v9) bag directory in MCAP; ROS-free.

What a bag written here holds (what a stock Jazzy ``ros2 bag info/play/reindex`` reads, see PLATFORM.md):

- a directory ``<bag>/`` with ``<bag>_0.mcap`` and ``metadata.yaml`` (``rosbag2_bagfile_information``,
  version 9, every key present: :data:`~lff_bringup.bag.metadata.METADATA_V9_KEYS`);
- MCAP, profile ``ros2``, written with the PyPI ``mcap`` writer: one schema per type (encoding ``ros2msg``,
  the concatenated ``.msg`` text with its dependencies, delimited the way rosbag2's local message
  definition source does), one channel per topic (encoding ``cdr``, metadata ``offered_qos_profiles``
  (YAML, v9 spelling) and ``topic_type_hash`` (RIHS01)), chunks with message indexes and CRCs, message
  sequence numbers and publish times, the ``rosbag2`` metadata record (``serialized_metadata``,
  ``ROS_DISTRO``), chunk indexes, Statistics, summary offsets.

Crash safety: :class:`BagWriter` closes the open chunk and flushes the file every ``flush_period_s``
(default 0.5 s), so a ``kill -9`` loses at most that plus the bytes in flight.

Why hand-written (on the ``mcap`` writer) instead of the pinned ``rosbags.rosbag2.Writer(path, version=9,
storage_plugin=StoragePlugin.MCAP)``, measured with ``benchmarks/bench_bag_writer.py``:

- ``kill -9`` after 5 s at 1 kHz: this writer keeps 4506 of 4999 messages (0.49 s lost); rosbags keeps
  none (a 0 B file: its chunk closes only at 1 MiB of messages and its file is never flushed before
  ``close()``; it has no public flush). Poking its private ``storage.close_chunk()`` / ``storage.bio``
  every 0.5 s keeps 4509, but then the wrapper depends on rosbags internals and still gets the rest wrong:
- its closed bag fails :func:`~lff_bringup.bag.check.check_bag` three ways: the file is ``<bag>.mcap``
  (``ros2 bag reindex`` wants ``<bag>_N.mcap``), channels lack ``topic_type_hash``, the ``rosbag2``
  record lacks ``ROS_DISTRO``; it also writes sequence 0, publish time = log time (``write`` cannot take
  ``publish_time_ns``) and chunk CRC 0 (recovery cannot tell a corrupt chunk);
- speed is not the reason: 3.6-4.0 us a message here with the fast chunk builder, rosbags 3.9-4.0 us
  (two runs on a shared 2-core machine: the same within noise), the stock ``mcap`` chunk builder 5.5 us
  (300k WrenchStamped, none or zstd, including close).
"""

from __future__ import annotations

import os
import struct
import time
from collections.abc import Mapping, Sequence
from itertools import chain
from pathlib import Path
from typing import Any

from lff_bringup.bag.metadata import (
    ROS_DISTRO,
    SERIALIZATION_FORMAT,
    BagError,
    MessageDefinitionSource,
    TopicRecord,
    _dump_yaml,
    _lib_version,
    build_metadata,
    qos_yaml,
    write_metadata_yaml,
)

__all__ = ["BagWriter"]


def _compression(name: str) -> Any:
    from mcap.writer import CompressionType

    table = {"none": CompressionType.NONE, "": CompressionType.NONE, "zstd": CompressionType.ZSTD,
             "lz4": CompressionType.LZ4}
    try:
        return table[name.lower()]
    except KeyError:
        raise BagError(f"unknown chunk compression {name!r} (none, zstd, lz4)") from None


class _FastMessageIndexMixin:
    """MessageIndex.write with one struct.pack for all entries (the stock one packs each entry twice);
    the bytes are identical."""

    channel_id: int
    records: list[tuple[int, int]]

    def write(self, stream: Any) -> None:
        from mcap.opcode import Opcode

        n = len(self.records)
        stream.start_record(Opcode.MESSAGE_INDEX)
        stream.write(struct.pack("<HI", self.channel_id, n * 16))
        if n:
            stream.write(struct.pack(f"<{2 * n}Q", *chain.from_iterable(self.records)))
        stream.finish_record()


def _install_fast_chunk_builder(writer: Any) -> bool:
    """Swap the ``mcap`` writer's chunk builder for one that writes the same bytes with fewer Python calls
    per message (one packed header instead of seven writes; message indexes packed at once). This keeps
    the recorder's writer thread's GIL holds short (a 0.5 s chunk of 15 kHz flushed in ~1 ms instead of ~7).
    Only done for the ``mcap`` versions whose private layout is the one checked by test_bagio (byte-identical
    output); otherwise the stock builder stays. Returns whether it was installed."""
    try:
        from mcap._chunk_builder import ChunkBuilder
        from mcap.opcode import Opcode
        from mcap.records import MessageIndex
    except ImportError:
        return False
    attr = "_Writer__chunk_builder"
    if type(getattr(writer, attr, None)) is not ChunkBuilder or _lib_version("mcap") not in _FAST_MCAP_VERSIONS:
        return False

    class FastMessageIndex(_FastMessageIndexMixin, MessageIndex):
        pass

    head = struct.Struct("<BQHIQQ")
    op = int(Opcode.MESSAGE)

    class FastChunkBuilder(ChunkBuilder):
        def add_message(self, message: Any) -> None:
            lt = message.log_time
            if self.num_messages == 0:
                self.message_start_time = lt
            elif lt < self.message_start_time:
                self.message_start_time = lt
            if lt > self.message_end_time:
                self.message_end_time = lt
            cid = message.channel_id
            idx = self.message_indices.get(cid)
            if idx is None:
                idx = self.message_indices[cid] = FastMessageIndex(channel_id=cid, records=[])
            rw = self.record_writer
            idx.records.append((lt, rw.count))
            self.num_messages += 1
            data = message.data
            rw.write(head.pack(op, 22 + len(data), cid, message.sequence, lt, message.publish_time))
            rw.write(data)

    setattr(writer, attr, FastChunkBuilder())
    return True


_FAST_MCAP_VERSIONS = frozenset({"1.6.0"})


class BagWriter:
    """Writes one rosbag2 bag directory (``<dir>/<dir name>_0.mcap`` + ``metadata.yaml``).

    Not thread-safe: one thread calls :meth:`add_topic` / :meth:`write` / :meth:`close` (the recorder's
    writer thread, under its lock). The open chunk is closed and the file flushed when a write or
    :meth:`tick` finds ``flush_period_s`` elapsed since the last flush, so a killed writer loses at most
    about that much.
    """

    def __init__(
        self,
        bag_dir: str | os.PathLike[str],
        *,
        compression: str = "zstd",
        chunk_size: int = 4 * 1024 * 1024,
        flush_period_s: float = 0.5,
        custom_data: Mapping[str, str] | None = None,
        ros_distro: str = ROS_DISTRO,
        definitions: MessageDefinitionSource | None = None,
        fsync: bool = False,
        fast: bool = True,
    ) -> None:
        from mcap.writer import IndexType, Writer

        self.bag_dir = Path(bag_dir)
        if self.bag_dir.exists() and not self.bag_dir.is_dir():
            raise BagError(f"{self.bag_dir} exists and is not a directory")
        if self.bag_dir.is_dir() and (any(self.bag_dir.glob("*.mcap")) or (self.bag_dir / "metadata.yaml").exists()):
            raise BagError(f"{self.bag_dir} already holds a bag; choose another output directory")
        if flush_period_s <= 0:
            raise BagError("flush_period_s must be > 0")
        self.bag_dir.mkdir(parents=True, exist_ok=True)
        self.relative_path = f"{self.bag_dir.resolve().name}_0.mcap"
        self.path = self.bag_dir / self.relative_path
        self.flush_period_s = float(flush_period_s)
        self.custom_data = dict(custom_data or {})
        self.ros_distro = ros_distro
        self.definitions = definitions or MessageDefinitionSource()
        self._fsync = fsync
        self._stream = open(self.path, "xb", buffering=1 << 20)
        self._mcap = Writer(
            self._stream, chunk_size=chunk_size, compression=_compression(compression),
            index_types=IndexType.ALL, repeat_channels=True, repeat_schemas=True, use_chunking=True,
            use_statistics=True, use_summary_offsets=True, enable_crcs=True,
        )
        self.fast_path = _install_fast_chunk_builder(self._mcap) if fast else False
        self._mcap.start(profile="ros2", library=f"lff-bagio (mcap-python {_lib_version('mcap')})")
        self._mcap.flush()
        self._schemas: dict[str, int] = {}
        self.topics: dict[int, TopicRecord] = {}
        self._by_name: dict[str, int] = {}
        self._seq: dict[int, int] = {}
        self.message_count = 0
        self.start_ns: int | None = None
        self.end_ns: int | None = None
        self._last_flush = time.monotonic()
        self.flushes = 0
        self.closed = False

    # -- topics ----------------------------------------------------------------
    def add_topic(
        self,
        name: str,
        type_name: str,
        *,
        offered_qos_profiles: Sequence[Mapping[str, Any]] = (),
        type_hash: str = "",
        definition: tuple[str, str] | None = None,
    ) -> int:
        """Register a topic (schema on first use of its type, then the channel); returns the channel id.

        ``definition``: ``(encoding, text)``; looked up with :class:`MessageDefinitionSource` if None.
        """
        if self.closed:
            raise BagError("bag is closed")
        if name in self._by_name:
            return self._by_name[name]
        if type_name not in self._schemas:
            if definition is None:
                try:
                    definition = self.definitions.full_text(type_name)
                except BagError:
                    definition = ("unknown", "")  # what rosbag2 writes when it finds no definition
            encoding, text = definition
            self._schemas[type_name] = self._mcap.register_schema(
                name=type_name, encoding=encoding, data=text.encode("utf-8"))
        if not type_hash:
            type_hash = self.definitions.type_hash(type_name)
        profiles = [dict(q) for q in offered_qos_profiles]
        cid = self._mcap.register_channel(
            topic=name, message_encoding=SERIALIZATION_FORMAT, schema_id=self._schemas[type_name],
            metadata={"offered_qos_profiles": qos_yaml(profiles), "topic_type_hash": type_hash},
        )
        self.topics[cid] = TopicRecord(name, type_name, profiles, type_hash)
        self._by_name[name] = cid
        self._seq[cid] = 0
        return cid

    def channel_id(self, name: str) -> int | None:
        return self._by_name.get(name)

    # -- messages --------------------------------------------------------------
    def write(self, channel_id: int, log_time_ns: int, data: bytes, publish_time_ns: int | None = None) -> None:
        """Append one serialized (CDR) message; ``log_time_ns`` is the receive time."""
        if self.closed:
            raise BagError("bag is closed")
        seq = self._seq[channel_id] + 1
        self._seq[channel_id] = seq
        self._mcap.add_message(
            channel_id=channel_id, log_time=log_time_ns, data=data,
            publish_time=log_time_ns if publish_time_ns is None else publish_time_ns, sequence=seq & 0xFFFFFFFF,
        )
        self.topics[channel_id].message_count += 1
        self.message_count += 1
        if self.start_ns is None or log_time_ns < self.start_ns:
            self.start_ns = log_time_ns
        if self.end_ns is None or log_time_ns > self.end_ns:
            self.end_ns = log_time_ns
        if time.monotonic() - self._last_flush >= self.flush_period_s:
            self.flush()

    def tick(self) -> None:
        """Flush if the flush period has elapsed (call it when idle)."""
        if not self.closed and time.monotonic() - self._last_flush >= self.flush_period_s:
            self.flush()

    def flush(self) -> None:
        """Close the open chunk (with its message indexes) and push everything to the OS."""
        if self.closed:
            return
        self._mcap.flush()
        if self._fsync:
            os.fsync(self._stream.fileno())
        self._last_flush = time.monotonic()
        self.flushes += 1

    # -- end -------------------------------------------------------------------
    def metadata(self) -> dict[str, Any]:
        start = self.start_ns or 0
        duration = (self.end_ns - self.start_ns) if self.start_ns is not None and self.end_ns is not None else 0
        return build_metadata(
            relative_path=self.relative_path, topics=list(self.topics.values()), starting_time_ns=start,
            duration_ns=duration, message_count=self.message_count, custom_data=self.custom_data,
            ros_distro=self.ros_distro,
        )

    def close(self) -> dict[str, Any]:
        """Finish the MCAP (rosbag2 record, indexes, statistics, summary) and write metadata.yaml."""
        if self.closed:
            return self.metadata()
        meta = self.metadata()
        self._mcap.add_metadata("rosbag2", {"serialized_metadata": _dump_yaml(meta), "ROS_DISTRO": self.ros_distro})
        self._mcap.finish()
        self._stream.flush()
        os.fsync(self._stream.fileno())
        self._stream.close()
        self.closed = True
        write_metadata_yaml(self.bag_dir, meta)
        return meta

    def abort(self) -> None:
        """Flush what was written and close the file without a summary (as a crash would leave it)."""
        if not self.closed:
            try:
                self._mcap.flush()
            finally:
                self._stream.close()
                self.closed = True

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
