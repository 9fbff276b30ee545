"""``lff-console --foxglove PORT``: the console's second way in, the Foxglove WebSocket protocol; ROS-free.

What it holds: :class:`FoxgloveBridge`, a Foxglove WebSocket server (the ``foxglove-sdk`` PyPI package, its
own Rust threads, in the console process beside the aiohttp server) that shows Foxglove Studio and any
other client of that protocol the same data, parameters and services as the page:

- *channels*: one per state topic (``/lff/master/state``, ``/lff/slave/state``, ``/lff/operator/target``)
  and ``/lff/channel/stats``, schema encoding ``ros2msg`` with the full concatenated definition the bag
  writer stores (:class:`lff_bringup.bag.metadata.MessageDefinitionSource`), message encoding ``cdr``: the
  serialized samples exactly as the console's raw subscriptions take them, every one, with the header
  stamp as log time. Fed by the console's sample hook (:attr:`LiveSource.sample_listeners
  <lff_bringup.console.server.LiveSource>`), about 30 times a second;
- *parameters* (capability ``parameters``): every parameter of every lff node the console discovered,
  named ``<node>.<param>`` with the node's full name, e.g. ``/master_controller.gain.alpha_max`` (the
  naming of ROS 2's foxglove_bridge). Values come from the console's cache (kept current by
  ``/parameter_events``); a set goes the browser's path (:meth:`LiveSource.request` with a ``set_param``
  request: checked against the node's descriptor, then sent to the node) and the reply carries the value
  the node holds afterwards; a refusal (out of range, read-only, the node's own reason) is also sent as a
  warning status message. Changes from elsewhere reach subscribed clients (``parametersSubscribe``);
- *services* (capability ``services``, ``std_srvs/srv/Trigger``, CDR): ``/lff_console/estop``,
  ``/lff_console/reset`` (the ``~/estop`` / ``~/reset`` of master_controller and slave, as the page's
  buttons: a software stop, not a safety-rated one) and ``/lff_console/start`` (``master_device_sim
  ~/start``).

What it may import: ``foxglove`` (foxglove-sdk), the console's ROS-free :mod:`~lff_bringup.console.protocol`
and :mod:`~lff_bringup.console.streams`, :mod:`lff_bringup.bag.metadata` (the schemas), numpy. The source object it serves (duck-typed: ``sample_listeners``,
``message_listeners``, ``control.values`` / ``control.descs``, ``request()``) is the console's
:class:`~lff_bringup.console.server.LiveSource`.
"""

from __future__ import annotations

import itertools
import struct
import threading
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from .protocol import ClientError, ParamDesc, Request

__all__ = [
    "SERVICES",
    "SERVICE_PREFIX",
    "SUBPROTOCOL",
    "TRIGGER_RESPONSE_DEF",
    "FoxgloveBridge",
    "FoxgloveBridgeError",
    "decode_trigger_response",
    "encode_trigger_response",
    "join_name",
    "lff_schemas",
    "split_name",
]

SUBPROTOCOL = "foxglove.sdk.v1"
"""The WebSocket subprotocol foxglove-sdk 0.30 accepts (clients must offer it)."""

SERVICE_PREFIX = "/lff_console/"
SERVICES = ("estop", "reset", "start")
"""The console ops offered as Foxglove services ``/lff_console/<op>``."""

TRIGGER_TYPE = "std_srvs/srv/Trigger"
TRIGGER_RESPONSE_DEF = "bool success\nstring message\n"
_CDR_LE = b"\x00\x01\x00\x00"  # CDR encapsulation header, little-endian


class FoxgloveBridgeError(RuntimeError):
    """The Foxglove server cannot start (foxglove-sdk missing, port taken, no schema for a topic)."""


# ------------------------------------------------------------------------------------------- schemas
def lff_schemas(topics: Mapping[str, str]) -> dict[str, tuple[str, str]]:
    """``{topic: (type name, ros2msg text)}`` for ``{topic: type name}``: each definition concatenated with
    its dependencies, as the bag writer stores them (:class:`~lff_bringup.bag.metadata.MessageDefinitionSource`).

    Raises :class:`FoxgloveBridgeError` when a definition is not installed."""
    from ..bag.metadata import BagError, MessageDefinitionSource

    source = MessageDefinitionSource()
    out = {}
    for topic, type_name in topics.items():
        try:
            encoding, text = source.full_text(type_name)
        except BagError as exc:
            raise FoxgloveBridgeError(f"{topic}: {exc}") from exc
        if encoding != "ros2msg":
            raise FoxgloveBridgeError(f"{topic}: schema encoding {encoding!r}, expected ros2msg")
        out[topic] = (type_name, text)
    return out


# ------------------------------------------------------------------------------------------- names
def join_name(node: str, param: str) -> str:
    """Foxglove parameter name of ``param`` of ``node`` (full node name): ``/master_controller.gain.alpha_max``."""
    return f"{node}.{param}"


def split_name(name: str) -> tuple[str, str]:
    """``(node, param)`` of a Foxglove parameter name; ROS node names hold no '.', so the first one splits.

    Raises :class:`~lff_bringup.console.protocol.ClientError` for a name that is not ``/node.param``."""
    node, dot, param = name.partition(".")
    if not dot or not node.startswith("/") or not param or node.endswith("/"):
        raise ClientError(f"parameter name {name!r} is not '/node.param' (e.g. /master_controller.gain.alpha_max)")
    return node, param


# ------------------------------------------------------------------------------------------- Trigger CDR
def encode_trigger_response(success: bool, message: str) -> bytes:
    """``std_srvs/srv/Trigger_Response`` as little-endian CDR (bool, then the string at 4-byte alignment)."""
    text = message.encode("utf-8") + b"\x00"
    body = struct.pack("<?3x", bool(success)) + struct.pack("<I", len(text)) + text
    return _CDR_LE + body


def decode_trigger_response(data: bytes) -> tuple[bool, str]:
    """Inverse of :func:`encode_trigger_response` (tests and tools)."""
    if data[:4] != _CDR_LE:
        raise ValueError("not little-endian CDR")
    success = data[4] != 0
    (n,) = struct.unpack_from("<I", data, 8)
    return success, data[12:12 + n - 1].decode("utf-8")


# ------------------------------------------------------------------------------------------- values
_PARAM_KINDS = {"double": "float64", "double_array": "float64_array", "byte_array": "byte_array"}


def _fox_value(desc: ParamDesc | None, value: Any) -> tuple[Any, str | None]:
    """A console parameter value as a Foxglove one and its type hint name (``float64`` for doubles)."""
    kind = desc.type if desc is not None else ""
    if kind == "double" and isinstance(value, str):  # the console's JSON-safe spelling of NaN / Inf
        value = float(value)
    if kind == "double" and isinstance(value, (int, float)) and not isinstance(value, bool):
        value = float(value)
    if kind == "double_array" and isinstance(value, list):
        value = [float(v) for v in value]
    if kind == "byte_array" and isinstance(value, list):
        value = bytes(value)
    return value, _PARAM_KINDS.get(kind)


class FoxgloveBridge:
    """``FoxgloveBridge(source, schemas, host=..., port=...)``; :meth:`start` / :meth:`stop`.

    ``schemas`` maps each topic to ``(type name, ros2msg text)``; samples of other topics are ignored.
    ``timeout`` bounds each parameter set and service call [s] (the control thread's own bound is the
    console's ``--timeout``; this one should be a little longer)."""

    def __init__(self, source: Any, schemas: Mapping[str, tuple[str, str]], *, host: str = "127.0.0.1",
                 port: int = 8765, timeout: float = 5.0, name: str = "lff-console") -> None:
        try:
            import foxglove  # noqa: F401
        except ImportError as exc:
            raise FoxgloveBridgeError("--foxglove needs the foxglove-sdk package (make setup installs it)") from exc
        self.source = source
        self.schemas = dict(schemas)
        self.host = host
        self.port = port
        self.timeout = timeout
        self.name = name
        self.server: Any = None
        self.context: Any = None
        self.channels: dict[str, Any] = {}
        self.published = 0
        self._ids = itertools.count(1)
        self._waiting: dict[str, tuple[threading.Event, list[dict[str, Any]]]] = {}
        self._lock = threading.Lock()
        self._subscribed_params: set[str] = set()

    # -- life ------------------------------------------------------------------------------------------
    def start(self) -> None:
        import foxglove
        from foxglove import (
            Capability,
            Context,
            MessageSchema,
            Schema,
            Service,
            ServiceSchema,
        )

        self.context = Context()
        for topic, (type_name, text) in self.schemas.items():
            schema = Schema(name=type_name, encoding="ros2msg", data=text.encode("utf-8"))
            self.channels[topic] = foxglove.Channel(topic, schema=schema, message_encoding="cdr", context=self.context)
        trigger = ServiceSchema(
            TRIGGER_TYPE,
            request=MessageSchema(encoding="cdr", schema=Schema(name=f"{TRIGGER_TYPE}_Request", encoding="ros2msg", data=b"")),
            response=MessageSchema(encoding="cdr", schema=Schema(name=f"{TRIGGER_TYPE}_Response", encoding="ros2msg",
                                                                 data=TRIGGER_RESPONSE_DEF.encode())))
        services = [Service(SERVICE_PREFIX + op, schema=trigger, handler=self._service_handler(op)) for op in SERVICES]
        try:
            self.server = foxglove.start_server(
                name=self.name, host=self.host, port=self.port, context=self.context,
                capabilities=[Capability.Parameters, Capability.Services],
                server_listener=_make_listener(self), supported_encodings=["cdr"], services=services)
        except Exception as exc:  # noqa: BLE001 - foxglove raises its own errors for a taken port
            raise FoxgloveBridgeError(f"cannot start the Foxglove server on {self.host}:{self.port}: {exc}") from exc
        self.port = self.server.port
        self.source.sample_listeners.append(self.on_samples)
        self.source.message_listeners.append(self.on_message)

    def stop(self) -> None:
        for lst, fn in ((getattr(self.source, "sample_listeners", []), self.on_samples),
                        (getattr(self.source, "message_listeners", []), self.on_message)):
            if fn in lst:
                lst.remove(fn)
        if self.server is not None:
            self.server.stop()
            self.server = None

    @property
    def url(self) -> str:
        host = "127.0.0.1" if self.host in ("0.0.0.0", "") else self.host
        return f"ws://{host}:{self.port}"

    # -- data ------------------------------------------------------------------------------------------
    def on_samples(self, topic: str, type_name: str, msgs: Sequence[bytes], stamps: np.ndarray | None) -> None:
        """The sample hook: every serialized sample of ``topic``, header stamps [s] (or None: now)."""
        channel = self.channels.get(topic)
        if channel is None or not msgs:
            return
        if stamps is not None and len(stamps) == len(msgs):
            ns = np.round(np.asarray(stamps, dtype=np.float64) * 1e9)
            times: Sequence[int | None] = [int(t) if t > 0 else None for t in ns.tolist()]
        else:
            times = [None] * len(msgs)
        log = channel.log
        for data, t in zip(msgs, times):
            log(bytes(data), log_time=t)
        self.published += len(msgs)

    # -- parameters ------------------------------------------------------------------------------------
    def _param(self, node: str, name: str) -> Any:
        from foxglove import Parameter, ParameterType

        desc = self.source.control.descs.get(node, {}).get(name)
        value, hint = _fox_value(desc, self.source.control.values.get(node, {}).get(name))
        kind = {"float64": ParameterType.Float64, "float64_array": ParameterType.Float64Array,
                "byte_array": ParameterType.ByteArray}.get(hint or "")
        return Parameter(join_name(node, name), value=value, type=kind)

    def get_parameters(self, names: Sequence[str]) -> list[Any]:
        descs = dict(self.source.control.descs)  # a copy: the control thread adds and drops nodes
        wanted: list[tuple[str, str]] = []
        if not names:
            wanted = [(n, p) for n in sorted(descs) for p in sorted(descs.get(n, {}))]
        else:
            for full in names:
                try:
                    node, name = split_name(full)
                except ClientError:
                    continue
                if name in descs.get(node, {}):
                    wanted.append((node, name))
        return [self._param(n, p) for n, p in wanted]

    def set_parameters(self, params: Sequence[Any]) -> list[Any]:
        """Each set through the console's checked path; the reply holds the values the nodes hold after it."""
        out = []
        for p in params:
            try:
                node, name = split_name(p.name)
                answer = self._call(Request("set_param", self._next_id(), {"node": node, "name": name,
                                                                            "value": _json_value(p.get_value())}))
            except ClientError as exc:
                self._warn(str(exc))
                continue
            if not answer.get("ok", False):
                reason = str(answer.get("message") or "refused")
                self._warn(reason if reason.startswith(node) else f"{node}: {reason}")
            if name in self.source.control.descs.get(node, {}):
                out.append(self._param(node, name))
        return out

    def on_message(self, message: Mapping[str, Any]) -> None:
        """The console's control messages: answers to our requests, and parameter events for subscribers."""
        rid = message.get("id")
        if message.get("type") == "result" and isinstance(rid, str):
            with self._lock:
                waiting = self._waiting.get(rid)
            if waiting is not None:
                waiting[1].append(dict(message))
                waiting[0].set()
            return
        if self.server is None:
            return
        if message.get("type") == "param_event":
            node = str(message["node"])
            changed = [self._param(node, n) for n in message.get("changed", {})
                       if n in self.source.control.descs.get(node, {})]
            if changed:
                self.server.publish_parameter_values(changed)
        elif message.get("type") == "params":
            node = str(message["node"])
            self.server.publish_parameter_values([self._param(node, n) for n in sorted(self.source.control.descs.get(node, {}))])

    # -- services --------------------------------------------------------------------------------------
    def _service_handler(self, op: str) -> Callable[[Any], bytes]:
        def handler(request: Any) -> bytes:
            if request.encoding != "cdr":
                raise ValueError(f"{SERVICE_PREFIX}{op}: request encoding {request.encoding!r}, expected cdr")
            answer = self._call(Request(op, self._next_id(), {}))
            return encode_trigger_response(bool(answer.get("ok")), str(answer.get("message", "")))

        return handler

    # -- plumbing --------------------------------------------------------------------------------------
    def _next_id(self) -> str:
        return f"foxglove-{next(self._ids)}"

    def _call(self, req: Request) -> dict[str, Any]:
        """``req`` through the source (checks, then the control thread); its result, bounded by ``timeout``."""
        event = threading.Event()
        box: list[dict[str, Any]] = []
        with self._lock:
            self._waiting[req.id] = (event, box)
        try:
            immediate = self.source.request(req)
            if immediate is not None:
                return immediate
            if not event.wait(self.timeout):
                return {"ok": False, "message": f"{req.op}: no answer within {self.timeout:.1f} s"}
            return box[0]
        finally:
            with self._lock:
                self._waiting.pop(req.id, None)

    def _warn(self, text: str) -> None:
        from foxglove import StatusLevel

        if self.server is not None:
            self.server.publish_status(text, StatusLevel.Warning)


def _json_value(value: Any) -> Any:
    """A Foxglove parameter value as the JSON-like value the console's checks take."""
    if isinstance(value, (bytes, bytearray)):
        return list(value)
    if isinstance(value, tuple):
        return list(value)
    return value


def _make_listener(bridge: FoxgloveBridge) -> Any:
    """foxglove-sdk's callbacks (called on its own threads) into the bridge; the other callbacks keep
    :class:`foxglove.websocket.ServerListener`'s defaults."""
    from foxglove.websocket import ServerListener

    class Listener(ServerListener):
        def on_get_parameters(self, client: Any, param_names: list[str], request_id: str | None = None) -> list[Any]:
            return bridge.get_parameters(param_names)

        def on_set_parameters(self, client: Any, parameters: list[Any], request_id: str | None = None) -> list[Any]:
            return bridge.set_parameters(parameters)

    return Listener()
