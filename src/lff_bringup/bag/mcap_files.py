"""Low-level MCAP access shared by the checks, recovery and the reader (package-internal helpers).

The bag files of a directory, the MCAP summary (None after a crash), chunk decompression, the ``rosbag2``
metadata record, metadata rebuilt from a summary, and a stream scan that stops quietly at the first broken
record (complete, CRC-checked chunks only). Hand-written on the PyPI ``mcap`` reader because the pinned
``rosbags`` readers need a finalised bag (or a whole-file scan without telling where the readable part
ends), and :func:`~lff_bringup.bag.recovery.recover` needs exactly that offset.
"""

from __future__ import annotations

import io
import os
import zlib
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

from lff_bringup.bag.metadata import (
    ROS_DISTRO,
    BagError,
    TopicRecord,
    _parse_qos_yaml,
    build_metadata,
    read_metadata_yaml,
)

__all__ = [
    "_MAGIC",
    "_OP_MESSAGE",
    "_OP_CHUNK",
    "_MSG_HEADER",
    "_mcap_files",
    "_summary",
    "_decompress",
    "_rosbag2_record",
    "_topics_from_summary",
    "_metadata_from_summary",
    "_scan",
    "_iter_records",
]

_MAGIC = b"\x89MCAP0\r\n"
_OP_MESSAGE = 0x05
_OP_CHUNK = 0x06
_MSG_HEADER = 1 + 8 + 2 + 4 + 8 + 8  # opcode, length, channel id, sequence, log time, publish time


def _mcap_files(bag: Path) -> list[Path]:
    if bag.is_file():
        return [bag]
    if not bag.is_dir():
        raise BagError(f"{bag} does not exist")
    files = sorted(p for p in bag.glob("*.mcap"))
    if not files:
        raise BagError(f"{bag} holds no .mcap file (not an MCAP rosbag2 bag?)")
    meta_path = bag / "metadata.yaml"
    if meta_path.is_file():
        try:
            meta = read_metadata_yaml(bag)
            rel = [bag / p for p in meta.get("relative_file_paths") or []]
            if rel and all(p.is_file() for p in rel):
                return rel
        except BagError:
            pass
    return files


def _summary(path: Path) -> Any:
    """The MCAP summary (None when the file has none, e.g. after a crash)."""
    from mcap.reader import make_reader

    try:
        with open(path, "rb") as f:
            if os.fstat(f.fileno()).st_size < 2 * len(_MAGIC) + 29:
                return None
            f.seek(-len(_MAGIC), io.SEEK_END)
            if f.read(len(_MAGIC)) != _MAGIC:
                return None
            f.seek(0)
            return make_reader(f).get_summary()
    except Exception:  # noqa: BLE001 - anything unreadable is "no summary"
        return None


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if compression == "":
        return bytes(data)
    if compression == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.decompress(data)
    raise BagError(f"unsupported chunk compression {compression!r}")


def _rosbag2_record(path: Path, summary: Any) -> dict[str, str] | None:
    from mcap.reader import make_reader

    if summary is None or not summary.metadata_indexes:
        return None
    with open(path, "rb") as f:
        for md in make_reader(f).iter_metadata():
            if md.name == "rosbag2":
                return dict(md.metadata)
    return None


def _topics_from_summary(summary: Any) -> list[TopicRecord]:
    out = []
    counts = summary.statistics.channel_message_counts if summary.statistics else {}
    for cid, ch in sorted(summary.channels.items()):
        schema = summary.schemas.get(ch.schema_id)
        out.append(TopicRecord(
            name=ch.topic, type=schema.name if schema else "",
            offered_qos_profiles=_parse_qos_yaml(ch.metadata.get("offered_qos_profiles", "")),
            type_description_hash=ch.metadata.get("topic_type_hash", ""),
            serialization_format=ch.message_encoding, message_count=int(counts.get(cid, 0)),
        ))
    return out


def _metadata_from_summary(path: Path, summary: Any, custom_data: Mapping[str, str] | None = None,
                           ros_distro: str = ROS_DISTRO) -> dict[str, Any]:
    st = summary.statistics
    topics = _topics_from_summary(summary)
    # merge topics with the same name (several channels) the way rosbag2 lists them: one entry per channel
    start = int(st.message_start_time) if st and st.message_count else 0
    duration = int(st.message_end_time - st.message_start_time) if st and st.message_count else 0
    return build_metadata(
        relative_path=path.name, topics=topics, starting_time_ns=start, duration_ns=duration,
        message_count=int(st.message_count) if st else 0, custom_data=custom_data, ros_distro=ros_distro,
    )


def _scan(path: Path) -> dict[str, Any]:
    """Stream-read an MCAP (complete chunks only): counts per topic, time range, good end offset."""
    out: dict[str, Any] = {"count": 0, "start": None, "end": None, "topics": {}, "good_end": 0, "error": ""}
    channels: dict[int, Any] = {}
    schemas: dict[int, Any] = {}
    for rec, end in _iter_records(path, out):
        kind = type(rec).__name__
        if kind == "Schema":
            schemas[rec.id] = rec
        elif kind == "Channel":
            channels[rec.id] = rec
            sc = schemas.get(rec.schema_id)
            out["topics"].setdefault(rec.topic, {
                "type": sc.name if sc else "", "count": 0,
                "type_hash": rec.metadata.get("topic_type_hash", ""),
                "qos": _parse_qos_yaml(rec.metadata.get("offered_qos_profiles", "")),
            })
        elif kind == "Message":
            ch = channels.get(rec.channel_id)
            if ch is None:
                continue
            out["topics"][ch.topic]["count"] += 1
            out["count"] += 1
            out["start"] = rec.log_time if out["start"] is None else min(out["start"], rec.log_time)
            out["end"] = rec.log_time if out["end"] is None else max(out["end"], rec.log_time)
    return out


def _iter_records(path: Path, state: dict[str, Any]) -> Iterator[tuple[Any, int]]:
    """Records of the data section, chunk by chunk; stops quietly at the first broken record.

    ``state["good_end"]`` is the file offset after the last complete record, ``state["error"]`` why it
    stopped early ('' at a proper end). Chunks are yielded only when complete and their CRC matches.
    """
    from mcap.stream_reader import StreamReader, breakup_chunk

    with open(path, "rb") as f:
        reader = StreamReader(f, skip_magic=False, emit_chunks=True, validate_crcs=False,
                              record_size_limit=1 << 31)
        it = reader.records
        while True:
            try:
                rec = next(it)
            except StopIteration:
                return
            except Exception as exc:  # noqa: BLE001 - truncated or corrupt tail
                state["error"] = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
                return
            kind = type(rec).__name__
            if kind == "Chunk":
                try:
                    data = _decompress(rec.compression, rec.data, rec.uncompressed_size)
                    if rec.uncompressed_crc and zlib.crc32(data) != rec.uncompressed_crc:
                        raise BagError("chunk CRC mismatch")
                    records = breakup_chunk(rec, validate_crc=False)
                except Exception as exc:  # noqa: BLE001
                    state["error"] = f"broken chunk: {exc}"
                    return
                state["good_end"] = f.tell()
                for r in records:
                    yield r, state["good_end"]
            elif kind in ("DataEnd", "Footer"):
                state["good_end"] = f.tell()
                return
            else:
                state["good_end"] = f.tell()
                yield rec, state["good_end"]
