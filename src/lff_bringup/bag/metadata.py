"""rosbag2 Jazzy ``metadata.yaml`` version 9, the v9 QoS spelling and full message definitions; ROS-free.

What it holds: :class:`BagError` (every bag module raises it), the v9 key lists (:data:`METADATA_V9_KEYS`,
:data:`TOPIC_METADATA_KEYS`, :data:`QOS_KEYS`: every key Jazzy's rosbag2 reads, see PLATFORM.md),
:func:`qos_dict` / :func:`qos_yaml` (offered QoS profiles as rosbag2 v9 writes them), :class:`TopicRecord`,
:func:`build_metadata` / :func:`write_metadata_yaml` / :func:`read_metadata_yaml` /
:func:`metadata_problems`, and :class:`MessageDefinitionSource` (schema text and RIHS01 hash of a type).

Why hand-written rather than taken from the pinned ``rosbags`` (0.11.9): its ``rosbag2.Writer`` builds
``metadata.yaml`` only inside ``Writer.close()``; :func:`~lff_bringup.bag.recovery.recover` and
:func:`~lff_bringup.bag.check.check_bag` need it for a bag no writer closed (after ``kill -9``), and
:class:`~lff_bringup.bag.writer.BagWriter` is not the rosbags writer (``benchmarks/bench_bag_writer.py``:
rosbags keeps 0 of 4999 messages on ``kill -9``). Schemas are the installed ``.msg`` text concatenated
the way rosbag2's local message definition source does (comments kept; rosbags' ``generate_msgdef``
drops them); hashes come from the rosidl ``<Name>.json``, and only when that is missing from rosbags'
``hash_rihs01`` (it agrees for the Jazzy types and, registered from the ``.msg`` text, for all five
lff_interfaces types: bench_bag_writer.py).
"""

from __future__ import annotations

import json
import os
import re
import sys
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from importlib.metadata import PackageNotFoundError, version
from importlib.util import find_spec
from pathlib import Path
from typing import Any

import yaml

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
