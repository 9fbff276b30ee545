"""The console's WebSocket protocol; ROS-free.

Server to browser:

- binary *batch* frames, ~30 Hz: ``b"LFFB"``, ``uint32`` header length, a UTF-8 JSON header, zero padding
  to a multiple of 8 bytes, then the float64 columns the header lists (``header["arrays"]``: ``[stream,
  field, n]`` in order, little-endian). Every sample that arrived since the last batch is in it: nothing is
  decimated to a rate cap (the browser draws min/max per pixel column for long windows). The header also
  carries the status (node statistics, channel, e-stop, RMSE per phase) and ``dropped``: batches this
  client lost because it read too slowly (its queue is bounded, the oldest batch goes first);
- JSON text frames: ``hello``, ``params`` (a node's parameters with their descriptors), ``param_event``,
  ``result`` (the answer to a request, with the node's reason when it refused), ``error`` (a malformed
  request; nothing was done).

Browser to server (JSON text): ``{"op": ..., "id": ...}`` with ``op`` one of :data:`OPS`. Every message is
checked here (:func:`parse_client_message`, :func:`check_value`) before anything reaches a node; a bad one
raises :class:`ClientError` with the message the page shows.
"""

from __future__ import annotations

import json
import math
import struct
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = [
    "MAGIC",
    "MAX_CLIENT_MESSAGE",
    "OPS",
    "ClientError",
    "ClientQueue",
    "ParamDesc",
    "Request",
    "check_value",
    "pack_batch",
    "parse_client_message",
    "unpack_batch",
]

MAGIC = b"LFFB"
_HEAD = struct.Struct("<4sI")
MAX_CLIENT_MESSAGE = 16 * 1024
"""Longest client message accepted [bytes]; a parameter value is never longer."""

# op -> required fields (besides op and id) and their Python types
OPS: dict[str, dict[str, type | tuple[type, ...]]] = {
    "set_param": {"node": str, "name": str, "value": (bool, int, float, str, list)},
    "refresh_params": {"node": str},
    "estop": {},
    "reset": {},
    "start": {},
    "replay": {"action": str},
}
REPLAY_ACTIONS = ("play", "pause", "seek", "speed")


class ClientError(ValueError):
    """A client message that cannot be acted on; ``str()`` is the text the page shows."""

    def __init__(self, message: str, request_id: Any = None) -> None:
        super().__init__(message)
        self.request_id = request_id


# ------------------------------------------------------------------------------------------- frames
def pack_batch(header: Mapping[str, Any], columns: Sequence[tuple[str, str, np.ndarray]]) -> bytes:
    """One binary batch frame: ``header`` (JSON) plus the float64 ``columns`` ``(stream, field, values)``."""
    arrays = [np.ascontiguousarray(v, dtype="<f8").reshape(-1) for _, _, v in columns]
    head = dict(header)
    head["arrays"] = [[s, f, int(a.size)] for (s, f, _), a in zip(columns, arrays)]
    text = json.dumps(head, separators=(",", ":"), allow_nan=False).encode()
    pad = (-(_HEAD.size + len(text))) % 8
    return b"".join([_HEAD.pack(MAGIC, len(text) + pad), text, b" " * pad, *[a.tobytes() for a in arrays]])


def unpack_batch(frame: bytes) -> tuple[dict[str, Any], dict[str, dict[str, np.ndarray]]]:
    """The inverse of :func:`pack_batch` (tests and tools): ``(header, {stream: {field: values}})``."""
    magic, hlen = _HEAD.unpack_from(frame, 0)
    if magic != MAGIC:
        raise ValueError("not a console batch frame")
    header = json.loads(frame[_HEAD.size:_HEAD.size + hlen].decode())
    off = _HEAD.size + hlen
    out: dict[str, dict[str, np.ndarray]] = {}
    for stream, name, n in header["arrays"]:
        out.setdefault(stream, {})[name] = np.frombuffer(frame, dtype="<f8", count=n, offset=off)
        off += 8 * n
    if off != len(frame):
        raise ValueError(f"batch frame has {len(frame) - off} bytes after its columns")
    return header, out


# ------------------------------------------------------------------------------------------- requests
@dataclass(frozen=True)
class Request:
    op: str
    id: Any
    args: dict[str, Any] = field(default_factory=dict)


def parse_client_message(text: str | bytes) -> Request:
    """A checked :class:`Request` from one client text frame; :class:`ClientError` otherwise."""
    if isinstance(text, bytes):
        try:
            text = text.decode("utf-8")
        except UnicodeDecodeError:
            raise ClientError("message is not UTF-8 text") from None
    if len(text) > MAX_CLIENT_MESSAGE:
        raise ClientError(f"message too long ({len(text)} > {MAX_CLIENT_MESSAGE} characters)")
    try:
        obj = json.loads(text, parse_constant=_no_constant)
    except (json.JSONDecodeError, ValueError) as exc:
        raise ClientError(f"message is not JSON: {exc}") from None
    if not isinstance(obj, dict):
        raise ClientError("message must be a JSON object")
    rid = obj.get("id")
    if rid is not None and (isinstance(rid, bool) or not isinstance(rid, (int, str))):
        raise ClientError("'id' must be an integer or a string")
    op = obj.get("op")
    if not isinstance(op, str) or op not in OPS:
        raise ClientError(f"unknown op {op!r}: one of {', '.join(OPS)}", rid)
    args: dict[str, Any] = {}
    for key, kind in OPS[op].items():
        if key not in obj:
            raise ClientError(f"{op}: missing '{key}'", rid)
        val = obj[key]
        if not isinstance(val, kind):
            raise ClientError(f"{op}: '{key}' has the wrong type ({type(val).__name__})", rid)
        args[key] = val
    optional = {"position", "speed"} if op == "replay" else set()
    extra = set(obj) - {"op", "id", *OPS[op], *optional}
    if extra:
        raise ClientError(f"{op}: unknown field(s) {', '.join(sorted(extra))}", rid)
    if op == "replay":
        action = args["action"]
        if action not in REPLAY_ACTIONS:
            raise ClientError(f"replay: action {action!r} is not one of {', '.join(REPLAY_ACTIONS)}", rid)
        if action in ("seek", "speed"):
            key = "position" if action == "seek" else "speed"
            val = obj.get(key)
            if isinstance(val, bool) or not isinstance(val, (int, float)) or not math.isfinite(val):
                raise ClientError(f"replay {action}: '{key}' must be a finite number", rid)
            if action == "speed" and not 0.05 <= val <= 20.0:
                raise ClientError(f"replay speed {val}: must be within 0.05 .. 20", rid)
            args[key] = float(val)
    return Request(op, rid, args)


def _no_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a number")


# ------------------------------------------------------------------------------------------- values
@dataclass(frozen=True)
class ParamDesc:
    """What the console knows of one parameter (from ``describe_parameters``), ROS-free."""

    name: str
    type: str  # bool, integer, double, string, bool_array, integer_array, double_array, string_array, byte_array
    read_only: bool = False
    description: str = ""
    min: float | None = None
    max: float | None = None
    step: float = 0.0
    choices: tuple[str, ...] = ()

    def to_json(self) -> dict[str, Any]:
        return {"name": self.name, "type": self.type, "read_only": self.read_only, "description": self.description,
                "min": self.min, "max": self.max, "step": self.step, "choices": list(self.choices)}


def _fmt(x: float) -> str:
    return f"{x:g}"


def check_value(desc: ParamDesc, value: Any) -> Any:
    """``value`` (from JSON) as the Python value of ``desc``'s type, within its range and choices.

    Raises :class:`ClientError` naming the parameter and what is wrong; nothing that fails here is sent."""
    name = desc.name
    if desc.read_only:
        raise ClientError(f"{name} is read-only (set at start-up)")
    kind = desc.type
    if kind == "bool":
        if not isinstance(value, bool):
            raise ClientError(f"{name}: expected true or false, got {value!r}")
        return value
    if kind in ("integer", "double"):
        if isinstance(value, str):
            text = value.strip()
            try:
                value = int(text) if kind == "integer" else float(text)
            except ValueError:
                raise ClientError(f"{name}: {value!r} is not a number") from None
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ClientError(f"{name}: expected a number, got {value!r}")
        if not math.isfinite(value):
            raise ClientError(f"{name}: {value} is not a finite number")
        if kind == "integer":
            if float(value) != int(value):
                raise ClientError(f"{name}: expected an integer, got {value}")
            value = int(value)
        else:
            value = float(value)
        if desc.min is not None and desc.max is not None and not desc.min <= value <= desc.max:
            raise ClientError(f"{name}: {_fmt(value)} is out of range [{_fmt(desc.min)}, {_fmt(desc.max)}]")
        return value
    if kind == "string":
        if not isinstance(value, str):
            raise ClientError(f"{name}: expected text, got {value!r}")
        if desc.choices and value not in desc.choices:
            raise ClientError(f"{name}: {value!r} is not one of {', '.join(desc.choices)}")
        return value
    if kind.endswith("_array"):
        if not isinstance(value, list):
            raise ClientError(f"{name}: expected a list")
        elem = kind[: -len("_array")]
        ok = {
            "bool": lambda v: isinstance(v, bool),
            "integer": lambda v: isinstance(v, int) and not isinstance(v, bool),
            "double": lambda v: isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v),
            "string": lambda v: isinstance(v, str),
            "byte": lambda v: isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= 255,
        }.get(elem)
        if ok is None or not all(ok(v) for v in value):
            raise ClientError(f"{name}: every element must be of type {elem}")
        return [float(v) for v in value] if elem == "double" else list(value)
    raise ClientError(f"{name}: parameters of type {kind} cannot be set from the console")


# ------------------------------------------------------------------------------------------- queue
class ClientQueue:
    """Bounded FIFO of frames for one client: when full, the oldest *batch* is dropped and counted (a
    slow browser costs the server at most ``maxlen`` frames). Text frames (answers, parameter events) are
    never dropped while batches are queued; beyond ``maxlen`` text frames the oldest one goes too."""

    def __init__(self, maxlen: int = 8) -> None:
        if maxlen < 1:
            raise ValueError("maxlen must be >= 1")
        self.maxlen = maxlen
        self._q: deque[bytes | str] = deque()
        self.dropped = 0
        self.dropped_text = 0
        self.bytes = 0

    def __len__(self) -> int:
        return len(self._q)

    def put(self, frame: bytes | str) -> None:
        self._q.append(frame)
        self.bytes += len(frame)
        while len(self._q) > self.maxlen:
            victim = next((f for f in self._q if isinstance(f, bytes)), None)
            if victim is None:
                victim = self._q[0]
                self.dropped_text += 1
            else:
                self.dropped += 1
            self._q.remove(victim)
            self.bytes -= len(victim)

    def get(self) -> bytes | str | None:
        if not self._q:
            return None
        frame = self._q.popleft()
        self.bytes -= len(frame)
        return frame
