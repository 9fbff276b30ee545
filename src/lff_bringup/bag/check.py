"""Checking and describing bags: :func:`check_bag`, :func:`bag_info`, :func:`format_info`; ROS-free.

:func:`check_bag` lists everything a stock Jazzy ``ros2 bag info/play/reindex`` needs that is missing or
inconsistent (PLATFORM.md, "rosbag2 files without rosbag2"); :func:`bag_info` is ``ros2 bag info`` from
the MCAP summary, or from a stream scan of an unfinished bag. Hand-written: ``rosbags`` reads bags but
does not say what rosbag2 would reject, and cannot describe an unfinalised file.
"""

from __future__ import annotations

import os
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from lff_bringup.bag.mcap_files import _mcap_files, _rosbag2_record, _scan, _summary, _topics_from_summary
from lff_bringup.bag.metadata import (
    ROS_DISTRO,
    SERIALIZATION_FORMAT,
    BagError,
    metadata_problems,
    read_metadata_yaml,
)

__all__ = ["check_bag", "bag_info", "format_info"]


def check_bag(bag_dir: str | os.PathLike[str]) -> list[str]:
    """Everything a Jazzy ``ros2 bag info/play`` needs that is missing or inconsistent; empty when fine."""
    bag = Path(bag_dir)
    problems: list[str] = []
    if not bag.is_dir():
        return [f"{bag} is not a directory"]
    try:
        meta = read_metadata_yaml(bag)
    except BagError as exc:
        meta = None
        problems.append(str(exc))
    if meta is not None:
        problems += metadata_problems(meta)
    try:
        files = _mcap_files(bag)
    except BagError as exc:
        return problems + [str(exc)]
    for p in files:
        if not re.fullmatch(r".+_\d+\.mcap", p.name):
            problems.append(f"{p.name}: not named <bag>_<N>.mcap (ros2 bag reindex looks for *_N.mcap)")
        summary = _summary(p)
        if summary is None:
            problems.append(f"{p.name}: no MCAP summary/footer (unfinished recording? run lff-bag recover)")
            continue
        if summary.statistics is None:
            problems.append(f"{p.name}: no Statistics record")
        if not summary.chunk_indexes:
            if summary.statistics and summary.statistics.message_count:
                problems.append(f"{p.name}: no chunk indexes")
        elif not all(ci.message_index_offsets for ci in summary.chunk_indexes):
            problems.append(f"{p.name}: chunks without message indexes")
        for cid, ch in summary.channels.items():
            for key in ("offered_qos_profiles", "topic_type_hash"):
                if key not in ch.metadata:
                    problems.append(f"{p.name}: channel {ch.topic} has no {key} metadata")
            if ch.schema_id not in summary.schemas:
                problems.append(f"{p.name}: channel {ch.topic} has no schema")
            if ch.message_encoding != SERIALIZATION_FORMAT:
                problems.append(f"{p.name}: channel {ch.topic} encoding {ch.message_encoding!r} != cdr")
        for sid, sc in summary.schemas.items():
            if sc.encoding != "ros2msg":
                problems.append(f"{p.name}: schema {sc.name} encoding {sc.encoding!r} (ros2msg expected)")
            elif not sc.data:
                problems.append(f"{p.name}: schema {sc.name} is empty")
        record = _rosbag2_record(p, summary)
        if record is None or "serialized_metadata" not in record:
            problems.append(f"{p.name}: no rosbag2 metadata record with serialized_metadata")
        else:
            inner = yaml.safe_load(record["serialized_metadata"])
            if not isinstance(inner, dict) or inner.get("ros_distro") != ROS_DISTRO:
                problems.append(f"{p.name}: rosbag2 record has ros_distro {inner.get('ros_distro') if isinstance(inner, dict) else None!r}")
        if meta is not None and summary.statistics is not None and len(files) == 1:
            st = summary.statistics
            if int(meta.get("message_count", -1)) != st.message_count:
                problems.append(f"metadata.yaml message_count {meta.get('message_count')} != MCAP statistics {st.message_count}")
            counts = {}
            for cid, ch in summary.channels.items():
                counts[ch.topic] = counts.get(ch.topic, 0) + int(st.channel_message_counts.get(cid, 0))
            for t in meta.get("topics_with_message_count") or []:
                name = t["topic_metadata"]["name"]
                if counts.get(name, 0) != int(t.get("message_count", -1)):
                    problems.append(f"topic {name}: metadata count {t.get('message_count')} != MCAP {counts.get(name, 0)}")
    return problems


def bag_info(bag_dir: str | os.PathLike[str]) -> dict[str, Any]:
    """Summary of a bag (like ``ros2 bag info``), from the MCAP summary or, if it has none, a scan."""
    bag = Path(bag_dir)
    files = _mcap_files(bag)
    has_meta = (bag / "metadata.yaml").is_file() if bag.is_dir() else False
    topics: dict[str, dict[str, Any]] = {}
    total = 0
    start: int | None = None
    end: int | None = None
    finalised = True
    size = 0
    for p in files:
        size += p.stat().st_size
        summary = _summary(p)
        if summary is not None and summary.statistics is not None:
            st = summary.statistics
            total += st.message_count
            if st.message_count:
                start = st.message_start_time if start is None else min(start, st.message_start_time)
                end = st.message_end_time if end is None else max(end, st.message_end_time)
            for t in _topics_from_summary(summary):
                e = topics.setdefault(t.name, {"type": t.type, "count": 0, "type_hash": t.type_description_hash,
                                               "qos": t.offered_qos_profiles})
                e["count"] += t.message_count
        else:
            finalised = False
            scan = _scan(p)
            total += scan["count"]
            if scan["count"]:
                start = scan["start"] if start is None else min(start, scan["start"])
                end = scan["end"] if end is None else max(end, scan["end"])
            for name, e in scan["topics"].items():
                te = topics.setdefault(name, {"type": e["type"], "count": 0, "type_hash": e["type_hash"], "qos": e["qos"]})
                te["count"] += e["count"]
    return {
        "path": str(bag),
        "files": [p.name for p in files],
        "size_bytes": size,
        "finalised": finalised and has_meta,
        "has_metadata_yaml": has_meta,
        "message_count": total,
        "start_ns": start or 0,
        "end_ns": end or 0,
        "duration_s": ((end - start) / 1e9) if start is not None and end is not None else 0.0,
        "topics": topics,
    }


def format_info(info: Mapping[str, Any]) -> str:
    """Human-readable :func:`bag_info` (laid out like ``ros2 bag info``)."""
    lines = [
        f"Files:             {', '.join(info['files'])}",
        f"Bag size:          {info['size_bytes'] / 1e6:.1f} MB",
        "Storage id:        mcap",
        f"Duration:          {info['duration_s']:.3f}s",
        f"Start:             {info['start_ns'] / 1e9:.9f}",
        f"End:               {info['end_ns'] / 1e9:.9f}",
        f"Messages:          {info['message_count']}",
        f"Finalised:         {'yes' if info['finalised'] else 'NO (no summary or no metadata.yaml: run lff-bag recover)'}",
        "Topic information:",
    ]
    for name, t in sorted(info["topics"].items()):
        lines.append(f"  Topic: {name} | Type: {t['type']} | Count: {t['count']} | Serialization Format: cdr")
    return "\n".join(lines)
