"""rosbag2 (Jazzy, metadata v9) bags in MCAP without rosbag2; ROS-free (numpy, PyYAML, ``mcap``, ``rosbags``).

What a bag written here holds (what a stock Jazzy ``ros2 bag info/play/reindex`` reads, see PLATFORM.md):

- a directory ``<bag>/`` with ``<bag>_0.mcap`` and ``metadata.yaml`` (``rosbag2_bagfile_information``,
  version 9, every key present: :data:`METADATA_V9_KEYS`, :data:`TOPIC_METADATA_KEYS`);
- MCAP, profile ``ros2``, written with the PyPI ``mcap`` writer: one schema per type (encoding ``ros2msg``,
  the concatenated ``.msg`` text with its dependencies, delimited the way rosbag2's local message
  definition source does), one channel per topic (encoding ``cdr``, metadata ``offered_qos_profiles``
  (YAML, v9 spelling) and ``topic_type_hash`` (RIHS01)), chunks with message indexes, the ``rosbag2``
  metadata record (``serialized_metadata``, ``ROS_DISTRO``), chunk indexes, Statistics, summary offsets.

Crash safety: :class:`BagWriter` closes the open chunk and flushes the file every ``flush_period_s``
(default 0.5 s), so a ``kill -9`` loses at most that plus the bytes in flight. :func:`recover` reads what
is left with the ``mcap`` stream reader (complete chunks only, CRC checked), rewrites an indexed MCAP and
``metadata.yaml``; it is idempotent.

Reading: :class:`BagReader` decodes CDR payloads straight into numpy columns (``field.sub`` names),
vectorised over all messages of a topic (field offsets follow the CDR alignment rules per message, so
strings and sequences of varying length are fine); types it cannot vectorise (sequences of strings or of
messages) fall back to the ``rosbags`` deserializer.
"""

from __future__ import annotations

import io
import json
import os
import re
import struct
import sys
import time
import zlib
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from importlib.metadata import PackageNotFoundError, version
from importlib.util import find_spec
from itertools import chain
from pathlib import Path
from typing import Any

import numpy as np
import yaml

__all__ = [
    "BagError",
    "METADATA_V9_KEYS",
    "TOPIC_METADATA_KEYS",
    "QOS_KEYS",
    "ROS_DISTRO",
    "qos_dict",
    "qos_yaml",
    "MessageDefinitionSource",
    "BagWriter",
    "build_metadata",
    "write_metadata_yaml",
    "read_metadata_yaml",
    "metadata_problems",
    "check_bag",
    "bag_info",
    "format_info",
    "RecoveryReport",
    "recover",
    "BagReader",
    "read_bag",
]

ROS_DISTRO = "jazzy"
METADATA_VERSION = 9
SERIALIZATION_FORMAT = "cdr"
STORAGE_ID = "mcap"

# Every key Jazzy's rosbag2 reads from metadata.yaml version 9 (yaml-cpp ``as<>`` throws on a missing one).
METADATA_V9_KEYS: tuple[str, ...] = (
    "version", "storage_identifier", "duration", "starting_time", "message_count",
    "topics_with_message_count", "compression_format", "compression_mode", "relative_file_paths",
    "files", "custom_data", "ros_distro",
)
TOPIC_METADATA_KEYS: tuple[str, ...] = (
    "name", "type", "serialization_format", "offered_qos_profiles", "type_description_hash",
)
QOS_KEYS: tuple[str, ...] = (
    "history", "depth", "reliability", "durability", "deadline", "lifespan", "liveliness",
    "liveliness_lease_duration", "avoid_ros_namespace_conventions",
)
FILE_KEYS: tuple[str, ...] = ("path", "starting_time", "duration", "message_count")

_INFINITE_NS = 9223372036854775807  # RMW_DURATION_INFINITE
_DELIM = "=" * 80 + "\n"


class BagError(Exception):
    """A bag is missing, malformed, or cannot be written; the message says what and where."""


def _lib_version(name: str) -> str:
    try:
        return version(name)
    except PackageNotFoundError:  # pragma: no cover
        return "unknown"


# --------------------------------------------------------------------------- QoS (v9 spelling)

# rmw enum values (rclpy uses the same numbers) -> rmw_qos_*_to_str names.
_HISTORY = {0: "system_default", 1: "keep_last", 2: "keep_all", 3: "unknown"}
_RELIABILITY = {0: "system_default", 1: "reliable", 2: "best_effort", 3: "unknown", 4: "best_available"}
_DURABILITY = {0: "system_default", 1: "transient_local", 2: "volatile", 3: "unknown", 4: "best_available"}
_LIVELINESS = {0: "system_default", 1: "automatic", 3: "manual_by_topic", 4: "unknown", 5: "best_available"}


def _policy(table: Mapping[int, str], value: Any) -> str:
    if isinstance(value, str):
        return value.lower()
    return table.get(int(value), "unknown")


def _rmw_time(ns: int | None) -> dict[str, int]:
    ns = _INFINITE_NS if ns is None or ns >= _INFINITE_NS or ns < 0 else int(ns)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def qos_dict(
    *, history: Any = 3, depth: int = 0, reliability: Any = 1, durability: Any = 2,
    deadline_ns: int | None = None, lifespan_ns: int | None = None, liveliness: Any = 1,
    liveliness_lease_duration_ns: int | None = None, avoid_ros_namespace_conventions: bool = False,
) -> dict[str, Any]:
    """One offered QoS profile as rosbag2 v9 writes it (enums as rmw strings, times as sec/nsec).

    Enums accept rmw/rclpy integers or names. Defaults: what a Fast DDS publisher reports for a RELIABLE /
    VOLATILE writer (history and depth are not sent in discovery: ``unknown`` / 0, as rosbag2 records them).
    """
    return {
        "history": _policy(_HISTORY, history),
        "depth": int(depth),
        "reliability": _policy(_RELIABILITY, reliability),
        "durability": _policy(_DURABILITY, durability),
        "deadline": _rmw_time(deadline_ns),
        "lifespan": _rmw_time(lifespan_ns),
        "liveliness": _policy(_LIVELINESS, liveliness),
        "liveliness_lease_duration": _rmw_time(liveliness_lease_duration_ns),
        "avoid_ros_namespace_conventions": bool(avoid_ros_namespace_conventions),
    }


def qos_yaml(profiles: Sequence[Mapping[str, Any]]) -> str:
    """The MCAP channel metadata ``offered_qos_profiles``: the profile list as a YAML string."""
    if not profiles:
        return ""
    return yaml.safe_dump([dict(p) for p in profiles], sort_keys=False, default_flow_style=False)


def _parse_qos_yaml(text: str) -> list[dict[str, Any]]:
    if not text:
        return []
    try:
        items = yaml.safe_load(text)
    except yaml.YAMLError:
        return []
    if not isinstance(items, list):
        return []
    out = []
    for item in items:
        if not isinstance(item, dict):
            continue
        d = dict(item)
        for key, table in (("history", _HISTORY), ("reliability", _RELIABILITY),
                           ("durability", _DURABILITY), ("liveliness", _LIVELINESS)):
            if key in d and not isinstance(d[key], str):
                d[key] = _policy(table, d[key])  # v8 integers -> v9 names
        out.append(d)
    return out


# --------------------------------------------------------------------------- message definitions

# A field type at the start of a line of a .msg file ("pkg/Type" in "pkg/Type[] name"), the same matching
# rosbag2's local message definition source uses to find dependencies.
_MSG_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_PRIMITIVES = frozenset({
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32", "uint32",
    "int64", "uint64", "string", "wstring",
})


def _split_type(type_name: str) -> tuple[str, str, str]:
    parts = type_name.strip("/").split("/")
    if len(parts) == 2:
        return parts[0], "msg", parts[1]
    if len(parts) == 3:
        return parts[0], parts[1], parts[2]
    raise BagError(f"type name {type_name!r} is not pkg/Name or pkg/msg/Name")


class MessageDefinitionSource:
    """Full message definitions and RIHS01 hashes, like rosbag2 stores them, without rosbag2.

    ``.msg`` files are looked up in ``<prefix>/share/<pkg>/msg/`` for every prefix of ``AMENT_PREFIX_PATH``,
    the running interpreter's prefix (the venv the wheels install into), the prefix a package's Python module
    lives under, and ``extra_share_dirs``. When a file is missing, the text ``rosbags`` generates from its
    Jazzy type store is used (same types, comments dropped). Hashes come from the rosidl ``<Name>.json``
    next to the ``.msg`` (what rclpy reports), else from ``rosbags``.
    """

    def __init__(self, extra_share_dirs: Iterable[str | os.PathLike[str]] = ()) -> None:
        self._extra = [Path(p) for p in extra_share_dirs]
        self._text_cache: dict[str, str | None] = {}
        self._typestore: Any = None

    def _share_dirs(self, pkg: str) -> list[Path]:
        dirs: list[Path] = list(self._extra)
        for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
            if prefix:
                dirs.append(Path(prefix) / "share")
        dirs.append(Path(sys.prefix) / "share")
        try:
            spec = find_spec(pkg)
        except (ImportError, ValueError):
            spec = None
        if spec is not None and spec.origin:
            # <prefix>/lib/pythonX.Y/site-packages/<pkg>/__init__.py (or local/lib/..., dist-packages)
            origin = Path(spec.origin).resolve()
            for parent in origin.parents:
                if parent.name == "lib" or parent.name == "lib64":
                    dirs.append(parent.parent / "share")
                    break
        seen: list[Path] = []
        for d in dirs:
            if d not in seen:
                seen.append(d)
        return seen

    def msg_file(self, type_name: str) -> Path | None:
        """The installed ``.msg`` file of ``pkg/msg/Name`` or ``pkg/Name``, if any."""
        pkg, ns, name = _split_type(type_name)
        for share in self._share_dirs(pkg):
            p = share / pkg / ns / f"{name}.msg"
            if p.is_file():
                return p
        return None

    def _msg_text(self, type_name: str) -> str | None:
        pkg, ns, name = _split_type(type_name)
        key = f"{pkg}/{ns}/{name}"
        if key not in self._text_cache:
            p = self.msg_file(key)
            self._text_cache[key] = p.read_text(encoding="utf-8") if p is not None else None
        return self._text_cache[key]

    @staticmethod
    def dependencies(text: str, package: str) -> list[str]:
        """``pkg/Name`` types a .msg text refers to (sorted, as rosbag2's std::set)."""
        deps = set()
        for m in _MSG_FIELD_TYPE.finditer(text):
            t = m.group(1)
            if t in _PRIMITIVES:
                continue
            deps.add(t if "/" in t else f"{package}/{t}")
        return sorted(deps)

    def _store(self) -> Any:
        if self._typestore is None:
            from rosbags.typesys import Stores, get_typestore

            self._typestore = get_typestore(Stores.ROS2_JAZZY)
        return self._typestore

    def full_text(self, type_name: str) -> tuple[str, str]:
        """``(encoding, text)`` of the schema: ``ros2msg`` and the concatenated definition.

        Raises :class:`BagError` when neither an installed ``.msg`` nor ``rosbags`` knows the type.
        """
        pkg, ns, name = _split_type(type_name)
        seen: set[str] = set()

        def recurse(t: str, depth: int) -> str:
            if depth <= 0:
                raise BagError(f"definition of {type_name} nests too deep")
            p, _, n = _split_type(t)
            text = self._msg_text(f"{p}/msg/{n}")
            if text is None:
                raise FileNotFoundError(t)
            out = text
            for dep in self.dependencies(text, p):
                if dep not in seen:
                    seen.add(dep)
                    out += "\n" + _DELIM + f"MSG: {dep}\n" + recurse(dep, depth - 1)
            return out

        if ns == "msg":
            try:
                return "ros2msg", recurse(f"{pkg}/{name}", 50)
            except FileNotFoundError:
                pass
        full = f"{pkg}/{ns}/{name}"
        store = self._store()
        if full in store.fielddefs:
            text, _ = store.generate_msgdef(full, ros_version=2)
            return "ros2msg", text
        raise BagError(f"no message definition found for {full} (no installed .msg, unknown to rosbags)")

    def type_hash(self, type_name: str) -> str:
        """RIHS01 hash of a type ('' if it cannot be determined)."""
        pkg, ns, name = _split_type(type_name)
        full = f"{pkg}/{ns}/{name}"
        for share in self._share_dirs(pkg):
            p = share / pkg / ns / f"{name}.json"
            if p.is_file():
                try:
                    for h in json.loads(p.read_text(encoding="utf-8")).get("type_hashes", []):
                        if h.get("type_name") == full:
                            return str(h["hash_string"])
                except (OSError, ValueError, KeyError, TypeError):
                    pass
        try:
            store = self._store()
            if full not in store.fielddefs:
                from rosbags.typesys import get_types_from_msg

                _, text = self.full_text(full)
                store.register(get_types_from_msg(text, full))
            return str(store.hash_rihs01(full))
        except Exception:  # noqa: BLE001 - a missing hash is recorded as ''
            return ""


# --------------------------------------------------------------------------- metadata


@dataclass
class TopicRecord:
    """One topic of a bag (what metadata.yaml and the MCAP channel say about it)."""

    name: str
    type: str
    offered_qos_profiles: list[dict[str, Any]] = field(default_factory=list)
    type_description_hash: str = ""
    serialization_format: str = SERIALIZATION_FORMAT
    message_count: int = 0


def build_metadata(
    *, relative_path: str, topics: Sequence[TopicRecord], starting_time_ns: int, duration_ns: int,
    message_count: int, custom_data: Mapping[str, str] | None = None, ros_distro: str = ROS_DISTRO,
) -> dict[str, Any]:
    """The ``rosbag2_bagfile_information`` map, version 9, every key present."""
    return {
        "version": METADATA_VERSION,
        "storage_identifier": STORAGE_ID,
        "duration": {"nanoseconds": int(duration_ns)},
        "starting_time": {"nanoseconds_since_epoch": int(starting_time_ns)},
        "message_count": int(message_count),
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": t.name,
                    "type": t.type,
                    "serialization_format": t.serialization_format,
                    "offered_qos_profiles": [dict(q) for q in t.offered_qos_profiles],
                    "type_description_hash": t.type_description_hash,
                },
                "message_count": int(t.message_count),
            }
            for t in topics
        ],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [relative_path],
        "files": [
            {
                "path": relative_path,
                "starting_time": {"nanoseconds_since_epoch": int(starting_time_ns)},
                "duration": {"nanoseconds": int(duration_ns)},
                "message_count": int(message_count),
            }
        ],
        "custom_data": {str(k): str(v) for k, v in (custom_data or {}).items()},
        "ros_distro": ros_distro,
    }


def _dump_yaml(obj: Any) -> str:
    return yaml.safe_dump(obj, sort_keys=False, default_flow_style=False, width=1 << 16)


def write_metadata_yaml(bag_dir: str | os.PathLike[str], metadata: Mapping[str, Any]) -> Path:
    """Write ``<bag_dir>/metadata.yaml`` atomically (temp file + fsync + rename)."""
    path = Path(bag_dir) / "metadata.yaml"
    tmp = path.with_name("metadata.yaml.tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(_dump_yaml({"rosbag2_bagfile_information": dict(metadata)}))
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    return path


def read_metadata_yaml(bag_dir: str | os.PathLike[str]) -> dict[str, Any]:
    """The ``rosbag2_bagfile_information`` map of a bag directory."""
    path = Path(bag_dir) / "metadata.yaml"
    try:
        doc = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise BagError(f"cannot read {path}: {exc}") from exc
    except yaml.YAMLError as exc:
        raise BagError(f"{path} is not valid YAML: {exc}") from exc
    if not isinstance(doc, dict) or not isinstance(doc.get("rosbag2_bagfile_information"), dict):
        raise BagError(f"{path} has no rosbag2_bagfile_information map")
    return doc["rosbag2_bagfile_information"]


def metadata_problems(meta: Mapping[str, Any]) -> list[str]:
    """What a Jazzy rosbag2 (v9 reader) would reject or misread in ``meta``; empty when fine."""
    problems: list[str] = []
    for key in METADATA_V9_KEYS:
        if key not in meta:
            problems.append(f"missing key {key}")
    if meta.get("version") != METADATA_VERSION:
        problems.append(f"version is {meta.get('version')!r}, expected {METADATA_VERSION}")
    if not isinstance(meta.get("duration"), dict) or "nanoseconds" not in meta["duration"]:
        problems.append("duration.nanoseconds missing")
    if not isinstance(meta.get("starting_time"), dict) or "nanoseconds_since_epoch" not in meta["starting_time"]:
        problems.append("starting_time.nanoseconds_since_epoch missing")
    if not isinstance(meta.get("custom_data"), (dict, type(None))):
        problems.append("custom_data is not a map")
    if not isinstance(meta.get("ros_distro"), str):
        problems.append("ros_distro is not a string")
    for i, f in enumerate(meta.get("files") or []):
        for key in FILE_KEYS:
            if key not in f:
                problems.append(f"files[{i}] missing {key}")
    if not isinstance(meta.get("relative_file_paths"), list) or not meta.get("relative_file_paths"):
        problems.append("relative_file_paths is empty")
    total = 0
    for i, t in enumerate(meta.get("topics_with_message_count") or []):
        tm = t.get("topic_metadata") if isinstance(t, dict) else None
        if not isinstance(tm, dict):
            problems.append(f"topics_with_message_count[{i}] has no topic_metadata")
            continue
        if "message_count" not in t:
            problems.append(f"topic {tm.get('name')} has no message_count")
        total += int(t.get("message_count") or 0)
        for key in TOPIC_METADATA_KEYS:
            if key not in tm:
                problems.append(f"topic {tm.get('name')} missing {key}")
        qos = tm.get("offered_qos_profiles")
        if not isinstance(qos, list):
            problems.append(f"topic {tm.get('name')}: offered_qos_profiles is not a list (v9 wants a YAML list)")
        else:
            for q in qos:
                missing = [k for k in QOS_KEYS if k not in q]
                if missing:
                    problems.append(f"topic {tm.get('name')}: QoS profile missing {', '.join(missing)}")
                elif not isinstance(q["reliability"], str):
                    problems.append(f"topic {tm.get('name')}: QoS enums must be names in v9")
        h = tm.get("type_description_hash", "")
        if h and not str(h).startswith("RIHS01_"):
            problems.append(f"topic {tm.get('name')}: type_description_hash {h!r} is not RIHS01")
    if "message_count" in meta and total != meta["message_count"]:
        problems.append(f"message_count {meta['message_count']} != sum of topic counts {total}")
    return problems


# --------------------------------------------------------------------------- writer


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


# --------------------------------------------------------------------------- low-level MCAP access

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


# --------------------------------------------------------------------------- checks and info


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


# --------------------------------------------------------------------------- recovery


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


# --------------------------------------------------------------------------- fast reader


class _NotVectorizable(Exception):
    pass


_NP_TYPES: dict[str, tuple[str, int]] = {
    "bool": ("u1", 1), "byte": ("u1", 1), "char": ("u1", 1), "int8": ("i1", 1), "uint8": ("u1", 1),
    "int16": ("<i2", 2), "uint16": ("<u2", 2), "int32": ("<i4", 4), "uint32": ("<u4", 4),
    "int64": ("<i8", 8), "uint64": ("<u8", 8), "float32": ("<f4", 4), "float64": ("<f8", 8),
}
_MAX_VEC_STRING = 512
_DECODE_BATCH = 200_000  # messages per padded matrix (bounds memory to ~batch x message size)


def _concat(parts: list[np.ndarray]) -> np.ndarray:
    if len(parts) == 1:
        return parts[0]
    if any(p.dtype == object for p in parts) or len({p.shape[1:] for p in parts}) > 1:
        out = np.empty(sum(len(p) for p in parts), dtype=object)
        i = 0
        for p in parts:
            for row in p:
                out[i] = row
                i += 1
        return out
    return np.concatenate(parts)


class _CdrColumns:
    """Vectorised CDR (little-endian, XCDR1/plain) decoding of N messages of one type into columns.

    The type is compiled once into a flat list of field operations. All messages are copied into one
    zero-padded matrix (a row per message, bytes after the 4-byte encapsulation header), then the operations
    run on groups of rows that share one field offset: a field is a column slice of the group's rows. Where
    a string length or sequence count differs between messages, the group splits by that value (few distinct
    values) or continues with per-row offsets (many). Offsets follow the CDR alignment rules (primitives
    aligned to their size, string lengths and sequence counts to 4, an empty primitive sequence not aligned).
    """

    _SPLIT_MAX = 16

    def __init__(self, blob: bytes, start: np.ndarray, size: np.ndarray, typestore: Any) -> None:
        self.n = int(start.size)
        self.limit = size.astype(np.int64) - 4
        width = int(self.limit.max(initial=0))
        # one padded row per message: slicing a memoryview per message and joining is far cheaper than a
        # fancy-index gather of N x width bytes
        mv = memoryview(blob)
        s4 = (start.astype(np.int64) + 4).tolist()
        lim = self.limit.tolist()
        if self.n and int(self.limit.min()) == width:
            joined = b"".join([mv[a:a + width] for a in s4])
        else:
            pad = bytes(width)
            parts: list[Any] = []
            for a, n in zip(s4, lim):
                parts.append(mv[a:a + n])
                if n < width:
                    parts.append(pad[: width - n])
            joined = b"".join(parts)
        self.m = np.frombuffer(joined, dtype=np.uint8).reshape(self.n, width) if width else np.zeros((self.n, 0), np.uint8)
        self.width = width
        self.ts = typestore
        self.ops: list[tuple[Any, ...]] = []
        self.pieces: dict[str, list[tuple[np.ndarray | None, np.ndarray]]] = {}

    # -- compile -----------------------------------------------------------------
    def compile(self, typename: str, prefix: str = "") -> None:
        for fname, desc in self.ts.fielddefs[typename][1]:
            name = f"{prefix}{fname}"
            kind = int(desc[0])
            if kind == 2:  # NAME
                self.compile(desc[1], name + ".")
            elif kind == 1:  # BASE
                base = desc[1][0]
                if base == "string":
                    self.ops.append(("str", name))
                elif base in _NP_TYPES:
                    self.ops.append(("prim", name, base))
                else:
                    raise _NotVectorizable(base)
            elif kind == 3:  # fixed ARRAY
                sub, length = desc[1]
                if int(sub[0]) == 1 and sub[1][0] in _NP_TYPES:
                    self.ops.append(("arr", name, sub[1][0], int(length)))
                elif int(sub[0]) == 2:
                    for i in range(length):
                        self.compile(sub[1], f"{name}.{i}.")
                else:
                    raise _NotVectorizable("array of strings")
            elif kind == 4:  # SEQUENCE
                sub = desc[1][0]
                if int(sub[0]) == 1 and sub[1][0] in _NP_TYPES:
                    self.ops.append(("seq", name, sub[1][0]))
                else:
                    raise _NotVectorizable("sequence of strings or messages")
            else:  # pragma: no cover
                raise _NotVectorizable(str(desc))

    # -- run ---------------------------------------------------------------------
    def _take(self, rows: np.ndarray | None, p: Any, nbytes: int) -> np.ndarray:
        """Bytes [p, p+nbytes) of each row (p an int or one offset per row)."""
        lim = self.limit if rows is None else self.limit[rows]
        if np.any(p + nbytes > lim):
            raise _NotVectorizable("field beyond message end")
        if isinstance(p, (int, np.integer)):
            block = self.m[:, p:p + nbytes] if rows is None else self.m[rows, p:p + nbytes]
            return np.ascontiguousarray(block)
        rr = np.arange(self.n) if rows is None else rows
        return self.m[rr[:, None], p[:, None] + np.arange(nbytes)]

    @staticmethod
    def _align(p: Any, a: int) -> Any:
        return p if a <= 1 else (p + (a - 1)) & -a

    def _emit(self, name: str, rows: np.ndarray | None, vals: np.ndarray) -> None:
        self.pieces.setdefault(name, []).append((rows, vals))

    def run(self) -> dict[str, np.ndarray]:
        if self.n:
            self._run(None, 0, 0)
        else:
            for op in self.ops:
                self.pieces[op[1]] = []
        return self._assemble()

    def _count(self, rows: np.ndarray | None, p: Any) -> tuple[Any, np.ndarray]:
        p = self._align(p, 4)
        c = self._take(rows, p, 4).view("<u4").reshape(-1).astype(np.int64)
        return p + 4, c

    def _run(self, rows: np.ndarray | None, p: Any, k: int) -> None:
        nrows = self.n if rows is None else rows.size
        while k < len(self.ops):
            op = self.ops[k]
            kind, name = op[0], op[1]
            if kind == "prim" or kind == "arr":
                dt, sz = _NP_TYPES[op[2]]
                count = 1 if kind == "prim" else op[3]
                p = self._align(p, sz)
                raw = self._take(rows, p, sz * count)
                vals = raw.view(dt).reshape(nrows) if kind == "prim" else raw.view(dt).reshape(nrows, count)
                self._emit(name, rows, vals.astype(bool) if op[2] == "bool" else vals)
                p = p + sz * count
                k += 1
                continue
            # string or sequence: a length per row
            p, c = self._count(rows, p)
            uniq = np.unique(c)
            if uniq.size == 1:
                lengths: Any = int(uniq[0])
            elif uniq.size <= self._SPLIT_MAX and isinstance(p, (int, np.integer)):
                rr = np.arange(self.n) if rows is None else rows
                for u in uniq:
                    sel = c == u
                    sub = rr[sel]
                    self._one_var(op, sub, p, int(u))
                    self._run(sub, self._after(op, p, int(u)), k + 1)
                return
            else:
                lengths = c
            if isinstance(lengths, int):
                self._one_var(op, rows, p, lengths)
                p = self._after(op, p, lengths)
            else:
                self._ragged_var(op, rows, p, lengths)
                p = self._after(op, p, lengths)
            k += 1

    def _after(self, op: tuple[Any, ...], p: Any, length: Any) -> Any:
        if op[0] == "str":
            return p + length
        dt, sz = _NP_TYPES[op[2]]
        if isinstance(length, (int, np.integer)):
            return (self._align(p, sz) if length else p) + sz * length
        return np.where(length > 0, self._align(p, sz), p) + sz * length

    def _one_var(self, op: tuple[Any, ...], rows: np.ndarray | None, p: Any, length: int) -> None:
        nrows = self.n if rows is None else rows.size
        if op[0] == "str":
            if length < 1:
                raise _NotVectorizable("bad string length")
            if length == 1:
                self._emit(op[1], rows, np.full(nrows, "", dtype="U1"))
                return
            if length - 1 > _MAX_VEC_STRING:
                raise _NotVectorizable("long string")
            raw = self._take(rows, p, length - 1)
            self._emit(op[1], rows, _decode_strings(raw.view(f"S{length - 1}").reshape(nrows)))
            return
        dt, sz = _NP_TYPES[op[2]]
        if length == 0:
            self._emit(op[1], rows, np.zeros((nrows, 0), dtype=np.dtype(dt)))
            return
        q = self._align(p, sz)
        vals = self._take(rows, q, sz * length).view(dt).reshape(nrows, length)
        self._emit(op[1], rows, vals.astype(bool) if op[2] == "bool" else vals)

    def _ragged_var(self, op: tuple[Any, ...], rows: np.ndarray | None, p: Any, lengths: np.ndarray) -> None:
        rr = np.arange(self.n) if rows is None else rows
        p = np.broadcast_to(np.asarray(p, dtype=np.int64), lengths.shape)
        if op[0] == "str":
            if np.any(lengths < 1):
                raise _NotVectorizable("bad string length")
            longest = int(lengths.max()) - 1
            if longest > _MAX_VEC_STRING:
                raise _NotVectorizable("long string")
            if longest == 0:
                self._emit(op[1], rows, np.full(rr.size, "", dtype="U1"))
                return
            lim = self.limit[rr]
            if np.any(p + lengths - 1 > lim):
                raise _NotVectorizable("string beyond message end")
            cols = np.minimum(p[:, None] + np.arange(longest), self.width - 1)
            raw = self.m[rr[:, None], cols]
            raw = np.where(np.arange(longest)[None, :] < (lengths - 1)[:, None], raw, 0).astype(np.uint8)
            self._emit(op[1], rows, _decode_strings(np.ascontiguousarray(raw).view(f"S{longest}").reshape(rr.size)))
            return
        dt, sz = _NP_TYPES[op[2]]
        q = np.where(lengths > 0, self._align(p, sz), p)
        if np.any(q + lengths * sz > self.limit[rr]):
            raise _NotVectorizable("sequence beyond message end")
        vals = np.empty(rr.size, dtype=object)
        for i in range(rr.size):
            o = int(q[i])
            vals[i] = self.m[rr[i], o:o + sz * int(lengths[i])].copy().view(dt)
        self._emit(op[1], rows, vals)

    def _assemble(self) -> dict[str, np.ndarray]:
        out: dict[str, np.ndarray] = {}
        for name, pieces in self.pieces.items():
            if len(pieces) == 1 and pieces[0][0] is None:
                out[name] = pieces[0][1]
                continue
            if not pieces:
                out[name] = np.zeros(0)
                continue
            vals = [v for _, v in pieces]
            shapes = {v.shape[1:] for v in vals}
            kinds = {v.dtype.kind for v in vals}
            if len(shapes) == 1 and "O" not in kinds:
                if kinds <= {"U"}:
                    dtype = np.dtype(f"U{max(max(v.dtype.itemsize // 4, 1) for v in vals)}")
                else:
                    dtype = np.result_type(*vals)
                res = np.empty((self.n,) + next(iter(shapes)), dtype=dtype)
            else:
                res = np.empty(self.n, dtype=object)
                fixed = []
                for rows, v in pieces:
                    if v.dtype != object and v.ndim > 1:
                        obj = np.empty(v.shape[0], dtype=object)
                        obj[:] = list(v)
                        v = obj
                    fixed.append((rows, v))
                pieces = fixed
            for rows, v in pieces:
                res[slice(None) if rows is None else rows] = v
            out[name] = res
        return out


def _decode_strings(raw: np.ndarray) -> np.ndarray:
    """Bytes (``S`` dtype) to ``U``: decode each distinct value once."""
    if raw.size == 0:
        return np.zeros(0, dtype="U1")
    uniq, inv = np.unique(raw, return_inverse=True)
    dec = np.array([u.decode("utf-8", "replace") for u in uniq.tolist()] or [""])
    return dec[inv.reshape(-1)]


def _flatten_obj(obj: Any, prefix: str, out: dict[str, list[Any]]) -> None:
    slots = getattr(obj, "__dataclass_fields__", None)
    if slots is None:
        out.setdefault(prefix.rstrip("."), []).append(obj)
        return
    for name in slots:
        if name == "__msgtype__":
            continue
        val = getattr(obj, name)
        if hasattr(val, "__dataclass_fields__"):
            _flatten_obj(val, f"{prefix}{name}.", out)
        else:
            out.setdefault(f"{prefix}{name}", []).append(val)


@dataclass
class RawMessages:
    """Serialized messages of one topic, in log-time order."""

    topic: str
    type: str
    log_time: np.ndarray  # int64 ns
    publish_time: np.ndarray  # int64 ns
    buf: np.ndarray  # uint8 view of blob
    blob: bytes  # all chunks' records (the messages' bytes are inside)
    start: np.ndarray  # int64 offset of each message's data in buf
    size: np.ndarray  # int64 length of each message's data

    def __len__(self) -> int:
        return int(self.log_time.size)

    def data(self, i: int) -> bytes:
        o = int(self.start[i])
        return self.blob[o:o + int(self.size[i])]


class BagReader:
    """Fast reader of a bag directory or a single ``.mcap`` file into numpy.

    ``reader.topics``: ``{topic: {"type", "count", "definition"}}``. :meth:`arrays` returns, per topic, a dict
    of columns named by field path (``header.stamp.sec``, ``wrench.force.x``; primitive arrays become 2-D),
    plus ``log_time`` (receive time, int64 ns). A bag without a summary (crashed recorder) is read by a
    chunk scan (complete chunks only).
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self.files = _mcap_files(self.path)
        self._channels: dict[tuple[int, int], Any] = {}  # (file index, channel id) -> Channel
        self._schemas: dict[tuple[int, int], Any] = {}
        self._chunks: list[tuple[int, Any]] = []  # (file index, ChunkIndex) when indexed
        self._summaries: list[Any] = []
        self._unindexed: list[int] = []
        self.topics: dict[str, dict[str, Any]] = {}
        for fi, p in enumerate(self.files):
            s = _summary(p)
            self._summaries.append(s)
            if s is None or not all(ci.message_index_offsets for ci in s.chunk_indexes):
                self._unindexed.append(fi)
                self._scan_file(fi)
                continue
            for cid, ch in s.channels.items():
                self._channels[(fi, cid)] = ch
            for sid, sc in s.schemas.items():
                self._schemas[(fi, sid)] = sc
            for ci in s.chunk_indexes:
                self._chunks.append((fi, ci))
            counts = s.statistics.channel_message_counts if s.statistics else {}
            for cid, ch in s.channels.items():
                self._add_topic(fi, ch, int(counts.get(cid, 0)))
        self._typestore: Any = None
        self._raw_cache: dict[str, RawMessages] = {}
        self._blob: bytes | None = None
        self._buf = np.zeros(0, np.uint8)

    def _add_topic(self, fi: int, ch: Any, count: int) -> None:
        sc = self._schemas.get((fi, ch.schema_id))
        e = self.topics.setdefault(ch.topic, {"type": sc.name if sc else "", "count": 0,
                                              "definition": sc.data.decode("utf-8", "replace") if sc else "",
                                              "channels": []})
        e["count"] += count
        e["channels"].append((fi, ch.id))

    # -- unindexed files: one sequential scan ----------------------------------
    def _scan_file(self, fi: int) -> None:
        state: dict[str, Any] = {"good_end": 0, "error": ""}
        msgs: dict[int, list[Any]] = {}
        for rec, _ in _iter_records(self.files[fi], state):
            kind = type(rec).__name__
            if kind == "Schema":
                self._schemas[(fi, rec.id)] = rec
            elif kind == "Channel":
                if (fi, rec.id) not in self._channels:
                    self._channels[(fi, rec.id)] = rec
                    self._add_topic(fi, rec, 0)
            elif kind == "Message":
                msgs.setdefault(rec.channel_id, []).append(rec)
        self._scanned = getattr(self, "_scanned", {})
        for cid, recs in msgs.items():
            self._scanned[(fi, cid)] = recs
            ch = self._channels.get((fi, cid))
            if ch is not None:
                self.topics[ch.topic]["count"] += len(recs)

    # -- raw -------------------------------------------------------------------
    def _load(self) -> None:
        """Decompress every indexed chunk once into one blob; collect scanned messages after it."""
        if self._blob is not None:
            return
        parts: list[bytes] = []
        base = 0
        self._chunk_base: list[int] = []
        handles: dict[int, Any] = {}
        try:
            for fi, ci in self._chunks:
                fh = handles.get(fi)
                if fh is None:
                    fh = handles[fi] = open(self.files[fi], "rb")
                data = self._chunk_records(fh, ci)
                self._chunk_base.append(base)
                parts.append(data)
                base += len(data)
            # message indexes: {(file, channel): [(chunk number, entries)]}
            self._index: dict[tuple[int, int], list[tuple[int, np.ndarray]]] = {}
            for k, (fi, ci) in enumerate(self._chunks):
                fh = handles[fi]
                for cid, off in ci.message_index_offsets.items():
                    fh.seek(off)
                    _op, _length, _chan, nbytes = struct.unpack("<BQHI", fh.read(15))
                    entries = np.frombuffer(fh.read(nbytes), dtype="<u8").reshape(-1, 2)
                    self._index.setdefault((fi, cid), []).append((k, entries))
        finally:
            for fh in handles.values():
                fh.close()
        self._scan_base: dict[tuple[int, int], tuple[int, np.ndarray]] = {}
        for key, recs in getattr(self, "_scanned", {}).items():
            sizes = np.fromiter((len(r.data) for r in recs), dtype=np.int64, count=len(recs))
            starts = (np.concatenate(([0], np.cumsum(sizes)[:-1])) if len(recs) else np.zeros(0)).astype(np.int64)
            self._scan_base[key] = (base, starts)
            parts.append(b"".join(r.data for r in recs))
            base += int(sizes.sum())
        self._blob = b"".join(parts)
        self._buf = np.frombuffer(self._blob, dtype=np.uint8)

    def raw(self, topic: str) -> RawMessages:
        """All serialized messages of ``topic`` (log-time order)."""
        if topic in self._raw_cache:
            return self._raw_cache[topic]
        if topic not in self.topics:
            raise BagError(f"topic {topic} not in {self.path} (topics: {', '.join(sorted(self.topics))})")
        self._load()
        arr = self._buf
        lts, pts, sts, szs = [], [], [], []
        for key in self.topics[topic]["channels"]:
            for k, entries in self._index.get(key, []):
                offs = entries[:, 1].astype(np.int64) + self._chunk_base[k]
                if not offs.size:
                    continue
                head = arr[offs[:, None] + np.arange(_MSG_HEADER)]
                rec_len = np.ascontiguousarray(head[:, 1:9]).view("<u8").reshape(-1).astype(np.int64)
                lts.append(np.ascontiguousarray(head[:, 15:23]).view("<u8").reshape(-1).astype(np.int64))
                pts.append(np.ascontiguousarray(head[:, 23:31]).view("<u8").reshape(-1).astype(np.int64))
                sts.append(offs + _MSG_HEADER)
                szs.append(rec_len - (_MSG_HEADER - 9))
            if key in self._scan_base:
                base, starts = self._scan_base[key]
                recs = self._scanned[key]
                n = len(recs)
                lts.append(np.fromiter((r.log_time for r in recs), dtype=np.int64, count=n))
                pts.append(np.fromiter((r.publish_time for r in recs), dtype=np.int64, count=n))
                sts.append(starts + base)
                szs.append(np.fromiter((len(r.data) for r in recs), dtype=np.int64, count=n))
        cat = (lambda xs: np.concatenate(xs) if xs else np.zeros(0, np.int64))
        lt, pt, st, sz = cat(lts), cat(pts), cat(sts), cat(szs)
        order = np.argsort(lt, kind="stable")
        raw = RawMessages(topic, self.topics[topic]["type"], lt[order], pt[order], arr, self._blob, st[order], sz[order])
        self._raw_cache[topic] = raw
        return raw

    @staticmethod
    def _chunk_records(fh: Any, ci: Any) -> bytes:
        fh.seek(ci.chunk_start_offset)
        rec = fh.read(ci.chunk_length)
        # opcode u8, length u64, start u64, end u64, uncompressed size u64, crc u32, compression str, records
        o = 1 + 8 + 8 + 8
        usize, _crc, clen = struct.unpack_from("<QII", rec, o)
        o += 8 + 4 + 4
        compression = rec[o:o + clen].decode()
        o += clen
        (rlen,) = struct.unpack_from("<Q", rec, o)
        o += 8
        return _decompress(compression, rec[o:o + rlen], usize)

    # -- decoding ----------------------------------------------------------------
    def typestore(self) -> Any:
        """A rosbags type store of this bag's types, built from the bag's own schemas (a bag made with another
        version of a message decodes with the definitions it was recorded with); types whose schema is
        missing come from rosbags' Jazzy store."""
        if self._typestore is None:
            from rosbags.typesys import Stores, get_types_from_msg, get_typestore

            types: dict[str, Any] = {}
            missing = False
            for t in self.topics.values():
                if not t["type"]:
                    continue
                try:
                    if not t["definition"]:
                        raise ValueError("empty schema")
                    types.update(get_types_from_msg(t["definition"], t["type"]))
                except Exception:  # noqa: BLE001 - unparsable or empty schema
                    missing = True
            store = get_typestore(Stores.ROS2_JAZZY if missing else Stores.EMPTY)
            if missing:
                types = {k: v for k, v in types.items() if k not in store.fielddefs}
            store.register(types)
            self._typestore = store
        return self._typestore

    def arrays(self, topic: str) -> dict[str, np.ndarray]:
        """Columns of every field of ``topic`` (+ ``log_time``); vectorised, or via rosbags if it must."""
        raw = self.raw(topic)
        store = self.typestore()
        cols: dict[str, np.ndarray]
        if raw.type not in store.fielddefs:
            raise BagError(f"{topic}: no definition of {raw.type} in the bag or rosbags")
        try:
            if len(raw) and (np.any(raw.size < 4) or np.any(raw.buf[raw.start + 1] != 1) or np.any(raw.buf[raw.start] != 0)):
                raise _NotVectorizable("not little-endian plain CDR")
            cols = {}
            for lo in range(0, max(len(raw), 1), _DECODE_BATCH):
                sl = slice(lo, lo + _DECODE_BATCH)
                dec = _CdrColumns(raw.blob, raw.start[sl], raw.size[sl], store)
                dec.compile(raw.type)
                part = dec.run()
                for k, v in part.items():
                    cols.setdefault(k, []).append(v)
            cols = {k: _concat(v) for k, v in cols.items()}
        except _NotVectorizable:
            cols = self._arrays_slow(raw, store)
        cols["log_time"] = raw.log_time
        return cols

    @staticmethod
    def _arrays_slow(raw: RawMessages, store: Any) -> dict[str, np.ndarray]:
        lists: dict[str, list[Any]] = {}
        for i in range(len(raw)):
            msg = store.deserialize_cdr(raw.data(i), raw.type)
            _flatten_obj(msg, "", lists)
        out: dict[str, np.ndarray] = {}
        for k, v in lists.items():
            try:
                arr = np.asarray(v)
                if arr.dtype == object or (arr.ndim > 1 and not np.issubdtype(arr.dtype, np.number)):
                    raise ValueError
                out[k] = arr
            except (ValueError, TypeError):
                obj = np.empty(len(v), dtype=object)
                obj[:] = v
                out[k] = obj
        return out

    def messages(self, topic: str) -> list[Any]:
        """Deserialized messages (rosbags objects) of ``topic``: slow, for low-rate topics."""
        raw = self.raw(topic)
        store = self.typestore()
        return [store.deserialize_cdr(raw.data(i), raw.type) for i in range(len(raw))]


def read_bag(path: str | os.PathLike[str], topics: Iterable[str] | None = None) -> dict[str, dict[str, np.ndarray]]:
    """``{topic: columns}`` of a bag (every topic when ``topics`` is None; absent topics are skipped)."""
    reader = BagReader(path)
    names = list(reader.topics) if topics is None else [t for t in topics if t in reader.topics]
    return {t: reader.arrays(t) for t in names}
