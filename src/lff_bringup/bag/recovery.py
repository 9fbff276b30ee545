"""Recovery of a bag a crashed recorder left: :func:`recover`, :class:`RecoveryReport`; ROS-free.

:func:`recover` reads what is left with the ``mcap`` stream reader (complete chunks only, CRC checked),
rewrites an indexed MCAP and ``metadata.yaml``; it is idempotent. Hand-written: the pinned ``rosbags``
has no recovery (its writer only writes new bags, its readers want a finalised file), and rosbag2's own
``ros2 bag reindex`` is not available without ROS; ``benchmarks/bench_bag_writer.py`` runs it on bags
killed with ``kill -9``.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from lff_bringup.bag.mcap_files import _MAGIC, _iter_records, _metadata_from_summary, _rosbag2_record, _summary
from lff_bringup.bag.metadata import (
    ROS_DISTRO,
    BagError,
    TopicRecord,
    _dump_yaml,
    _lib_version,
    _parse_qos_yaml,
    build_metadata,
    metadata_problems,
    read_metadata_yaml,
    write_metadata_yaml,
)

__all__ = ["RecoveryReport", "recover"]


@dataclass
class RecoveryReport:
    """What :func:`recover` found and did."""

    bag_dir: str
    file: str
    action: str  # "none" (already valid), "metadata" (metadata.yaml rewritten), "rewritten"
    message_count: int
    topics: dict[str, int]
    duration_s: float
    lost_bytes: int = 0
    stop_reason: str = ""
    backup: str = ""

    def summary(self) -> str:
        what = {"none": "already a valid, finalised bag; nothing to do",
                "metadata": "MCAP was valid; wrote metadata.yaml",
                "rewritten": "rewrote an indexed MCAP from the readable part and wrote metadata.yaml"}[self.action]
        lines = [f"{self.bag_dir}: {what}",
                 f"  {self.message_count} messages, {len(self.topics)} topics, {self.duration_s:.3f} s"]
        if self.action == "rewritten":
            lines.append(f"  dropped {self.lost_bytes} unreadable bytes at the end ({self.stop_reason or 'end of file'})")
            if self.backup:
                lines.append(f"  original kept as {self.backup}")
        return "\n".join(lines)


def recover(bag_dir: str | os.PathLike[str], *, backup: bool = True, force: bool = False) -> RecoveryReport:
    """Make a valid, indexed bag out of what a crashed recorder left in ``bag_dir``.

    - MCAP already finalised (footer, summary, statistics): only (re)write ``metadata.yaml`` if it is
      missing or inconsistent (``action="metadata"``), else nothing (``"none"``): running twice is harmless.
    - Otherwise the file is stream-read up to the first incomplete or corrupt record (complete chunks only),
      rewritten with indexes, statistics and the rosbag2 record, and ``metadata.yaml`` is written
      (``"rewritten"``). The original is kept as ``<file>.orig`` when ``backup``.
    ``force`` rewrites even a valid file. Raises :class:`BagError` with the reason when nothing is readable.
    """
    bag = Path(bag_dir)
    if not bag.is_dir():
        raise BagError(f"{bag} is not a directory (give the bag directory, not the .mcap file)")
    mcaps = sorted(bag.glob("*.mcap"))
    if not mcaps:
        raise BagError(f"{bag} holds no .mcap file")
    if len(mcaps) > 1:
        raise BagError(f"{bag} holds {len(mcaps)} .mcap files; recover handles single-file bags")
    path = mcaps[0]
    old_meta: dict[str, Any] | None = None
    try:
        old_meta = read_metadata_yaml(bag)
    except BagError:
        old_meta = None
    custom = dict(old_meta.get("custom_data") or {}) if old_meta else {}
    summary = None if force else _summary(path)
    if summary is not None and summary.statistics is not None:
        record = _rosbag2_record(path, summary) or {}
        if not custom and record.get("serialized_metadata"):
            try:
                inner = yaml.safe_load(record["serialized_metadata"])
                custom = dict(inner.get("custom_data") or {})
            except (yaml.YAMLError, AttributeError):
                pass
        meta = _metadata_from_summary(path, summary, custom)
        report = _report(bag, path, meta)
        if old_meta is None or metadata_problems(old_meta) or _counts(old_meta) != _counts(meta):
            write_metadata_yaml(bag, meta)
            report.action = "metadata"
        return report

    # rewrite from the readable part
    from mcap.writer import CompressionType, IndexType, Writer

    tmp = path.with_name(path.name + ".recovering")
    state: dict[str, Any] = {"good_end": 0, "error": ""}
    size = path.stat().st_size
    schemas: dict[int, int] = {}
    channels: dict[int, int] = {}
    topic_of: dict[int, TopicRecord] = {}
    counts: dict[int, int] = {}
    start: int | None = None
    end: int | None = None
    n = 0
    header_ok = False
    with open(path, "rb") as f:
        header_ok = f.read(len(_MAGIC)) == _MAGIC
    if not header_ok:
        raise BagError(f"{path} does not start with the MCAP magic; not an MCAP file")
    with open(tmp, "wb") as out:
        w = Writer(out, chunk_size=4 * 1024 * 1024, compression=CompressionType.ZSTD, index_types=IndexType.ALL,
                   use_chunking=True, use_statistics=True, use_summary_offsets=True)
        w.start(profile="ros2", library=f"lff-bagio recover (mcap-python {_lib_version('mcap')})")
        raw_schemas: dict[int, Any] = {}
        for rec, _end in _iter_records(path, state):
            kind = type(rec).__name__
            if kind == "Schema":
                if rec.id not in schemas:
                    raw_schemas[rec.id] = rec
                    schemas[rec.id] = w.register_schema(rec.name, rec.encoding, rec.data)
            elif kind == "Channel":
                if rec.id not in channels and rec.schema_id in schemas:
                    channels[rec.id] = w.register_channel(rec.topic, rec.message_encoding, schemas[rec.schema_id],
                                                          dict(rec.metadata))
                    sc = raw_schemas[rec.schema_id]
                    topic_of[rec.id] = TopicRecord(
                        rec.topic, sc.name, _parse_qos_yaml(rec.metadata.get("offered_qos_profiles", "")),
                        rec.metadata.get("topic_type_hash", ""), rec.message_encoding)
                    counts[rec.id] = 0
            elif kind == "Message":
                cid = channels.get(rec.channel_id)
                if cid is None:
                    continue
                w.add_message(cid, rec.log_time, rec.data, rec.publish_time, rec.sequence)
                counts[rec.channel_id] += 1
                n += 1
                start = rec.log_time if start is None else min(start, rec.log_time)
                end = rec.log_time if end is None else max(end, rec.log_time)
            elif kind == "Metadata" and rec.name != "rosbag2":
                w.add_metadata(rec.name, dict(rec.metadata))
        for cid, t in topic_of.items():
            t.message_count = counts[cid]
        custom = {**custom, "lff.recovered": "true", "lff.recovered_lost_bytes": str(size - state["good_end"])}
        meta = build_metadata(
            relative_path=path.name, topics=list(topic_of.values()), starting_time_ns=start or 0,
            duration_ns=(end - start) if start is not None and end is not None else 0, message_count=n,
            custom_data=custom,
        )
        w.add_metadata("rosbag2", {"serialized_metadata": _dump_yaml(meta), "ROS_DISTRO": ROS_DISTRO})
        w.finish()
        out.flush()
        os.fsync(out.fileno())
    backup_path = ""
    if backup:
        orig = path.with_name(path.name + ".orig")
        if orig.exists():
            orig.unlink()
        os.replace(path, orig)
        backup_path = str(orig)
    os.replace(tmp, path)
    write_metadata_yaml(bag, meta)
    report = _report(bag, path, meta)
    report.action = "rewritten"
    report.lost_bytes = size - int(state["good_end"])
    report.stop_reason = state["error"] if report.lost_bytes else "the file ends after a complete record, without a footer"
    report.backup = backup_path
    return report


def _counts(meta: Mapping[str, Any]) -> dict[str, int]:
    return {t["topic_metadata"]["name"]: int(t["message_count"]) for t in meta.get("topics_with_message_count") or []}


def _report(bag: Path, path: Path, meta: Mapping[str, Any]) -> RecoveryReport:
    return RecoveryReport(
        bag_dir=str(bag), file=path.name, action="none", message_count=int(meta["message_count"]),
        topics=_counts(meta), duration_s=meta["duration"]["nanoseconds"] / 1e9,
    )
