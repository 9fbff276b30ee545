"""Client for the standard ROS 2 parameter services of any node (rclpy or rclcpp).

What comes from rclpy 7.1 (Jazzy):

* every service call: :class:`rclpy.parameter_client.AsyncParameterClient`
  (list, get, get types, describe, set, set atomically, delete) and its
  ``/parameter_events`` subscription (:meth:`ParameterClient.on_parameter_event`);
  ``ParameterClient.async_client`` is that object, for callers that want futures;
* ``rclpy.parameter.parameter_value_to_python`` behind :func:`value_to_python`.

What is hand-written here, and why (what rclpy lacks or does differently):

* bounded waits.  ``AsyncParameterClient`` returns futures and its
  ``wait_for_services`` sleeps in 0.25 s steps without checking the context
  and waits for all six services; :class:`ParameterClient` polls the
  readiness of the one service a call needs every 20 ms, spins (or waits on)
  each future up to ``timeout`` and cancels it on expiry, so every call is
  bounded and a shut-down context ends a wait at once;
* the lff errors (:class:`NodeNotFoundError`, :class:`ParameterNotFoundError`,
  :class:`ServiceTimeoutError`, ...) with the messages users see, and finding
  which names are undeclared when a batch answer is short (rclpy's
  ``get_parameters`` just answers fewer values);
* values from text and files with the declared type: :func:`value_from_text`
  (rclpy's ``get_parameter_value`` makes ``[1, 2.5]`` a string and raises on
  ``a: b: c``), :func:`coerce_value` (``3`` for a double parameter, ``12`` for a
  string one; rclpy sends the guessed type and the node rejects it);
* parameter files: :func:`parameters_from_file_dict` matches node keys with
  ``*``/``**`` wildcards (``/**``, ``/**/name``, ``/lff/*``) and merges nested
  groups; ``AsyncParameterClient.load_parameter_file`` knows only ``/**``,
  loads every node's entry, merges nested groups shallowly (a node's
  ``gain: {k_p}`` drops the wildcard's ``gain.k_d``) and re-parses each value
  from ``str()`` (the string ``'1.0'`` becomes a double).  :meth:`ParameterClient.load`
  also skips read-only parameters that are unchanged, so a dump loads back;
* :class:`ParamSession`: a private ``Context``, hidden node and executor, so a
  CLI or a worker thread never shares the control loop's executor.

Two ways to use it:

* :class:`ParamSession` owns a private :class:`rclpy.context.Context`, a
  short-lived hidden node and an executor (what ``lff-param`` and the
  recorder's snapshot thread use)::

      with ParamSession(ros_args=[], timeout=5.0) as session:
          client = session.client("/lff/master_controller")
          print(client.get_values(["k_p"]))

* :class:`ParameterClient` on a node you already have.  Pass the executor
  that spins it from this thread, or none if another thread spins it.

For a console (sliders from descriptors, live values from events), open a
session in the console's own worker thread and make every call from there::

      with ParamSession(timeout=2.0) as session:
          client = session.client("/lff/master_controller")
          infos = client.describe_all()       # name -> ParameterInfo(descriptor, value)
          client.on_parameter_event(on_event) # runs in this thread
          while running:
              outcomes, _ = client.set_from_text({"gain.k": "3"})  # node's reason on rejection
              session.spin_once(0.05)         # deliver parameter events

Value helpers (:func:`value_from_text`, :func:`coerce_value`, ...) and the
parameter-file helpers (:func:`nest_parameters`, :func:`parameters_from_file_dict`)
need no running node.
"""

from __future__ import annotations

import math
import os
import re
import threading
import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Dict, Iterable, List, Mapping, Optional, Sequence, Tuple

import yaml
from rcl_interfaces.msg import (
    Parameter as ParameterMsg,
    ParameterDescriptor,
    ParameterType,
    ParameterValue,
    SetParametersResult,
)

__all__ = [
    "DEFAULT_TIMEOUT",
    "ParamClientError",
    "NodeNotFoundError",
    "ParameterNotFoundError",
    "ParameterRejectedError",
    "ServiceTimeoutError",
    "ParamFileError",
    "SetOutcome",
    "ParameterInfo",
    "raise_for_outcomes",
    "ParameterClient",
    "ParamSession",
    "resolve_node_name",
    "type_name",
    "value_from_text",
    "value_from_python",
    "value_to_python",
    "coerce_value",
    "values_equal",
    "nest_parameters",
    "flatten_parameters",
    "parameters_from_file_dict",
    "read_parameter_file",
    "dump_document",
]

DEFAULT_TIMEOUT = 5.0
"""Default bound (seconds) for each service wait and each service call."""

_POLL_S = 0.02
_FULL_NODE_NAME = re.compile(r"(/[A-Za-z_][A-Za-z0-9_]*)+")

_TYPE_NAMES: Dict[int, str] = {
    ParameterType.PARAMETER_NOT_SET: "not set",
    ParameterType.PARAMETER_BOOL: "boolean",
    ParameterType.PARAMETER_INTEGER: "integer",
    ParameterType.PARAMETER_DOUBLE: "double",
    ParameterType.PARAMETER_STRING: "string",
    ParameterType.PARAMETER_BYTE_ARRAY: "byte array",
    ParameterType.PARAMETER_BOOL_ARRAY: "boolean array",
    ParameterType.PARAMETER_INTEGER_ARRAY: "integer array",
    ParameterType.PARAMETER_DOUBLE_ARRAY: "double array",
    ParameterType.PARAMETER_STRING_ARRAY: "string array",
}

_FIELDS: Dict[int, str] = {
    ParameterType.PARAMETER_BOOL: "bool_value",
    ParameterType.PARAMETER_INTEGER: "integer_value",
    ParameterType.PARAMETER_DOUBLE: "double_value",
    ParameterType.PARAMETER_STRING: "string_value",
    ParameterType.PARAMETER_BYTE_ARRAY: "byte_array_value",
    ParameterType.PARAMETER_BOOL_ARRAY: "bool_array_value",
    ParameterType.PARAMETER_INTEGER_ARRAY: "integer_array_value",
    ParameterType.PARAMETER_DOUBLE_ARRAY: "double_array_value",
    ParameterType.PARAMETER_STRING_ARRAY: "string_array_value",
}

_ARRAY_TYPES = frozenset(
    {
        ParameterType.PARAMETER_BYTE_ARRAY,
        ParameterType.PARAMETER_BOOL_ARRAY,
        ParameterType.PARAMETER_INTEGER_ARRAY,
        ParameterType.PARAMETER_DOUBLE_ARRAY,
        ParameterType.PARAMETER_STRING_ARRAY,
    }
)


# --------------------------------------------------------------------------- errors


class ParamClientError(Exception):
    """Base class of every error raised by this module."""


class NodeNotFoundError(ParamClientError):
    """The node's parameter services did not appear within the timeout."""

    def __init__(self, node_name: str, timeout: float) -> None:
        super().__init__(
            f"node '{node_name}' not found (no parameter services within {timeout:.1f} s)"
        )
        self.node_name = node_name
        self.timeout = timeout


class ParameterNotFoundError(ParamClientError):
    """One or more parameters are not declared (or not set) on the node."""

    def __init__(self, node_name: str, names: Sequence[str], detail: str = "") -> None:
        quoted = ", ".join(f"'{n}'" for n in names)
        noun = "parameter" if len(names) == 1 else "parameters"
        msg = f"{noun} {quoted} not declared on node '{node_name}'"
        super().__init__(msg + (f": {detail}" if detail else ""))
        self.node_name = node_name
        self.names = list(names)


class ParameterRejectedError(ParamClientError):
    """The node refused to set a parameter; ``reason`` is the node's text."""

    def __init__(self, name: str, reason: str) -> None:
        super().__init__(f"setting parameter '{name}' failed: {reason}")
        self.name = name
        self.reason = reason


class ServiceTimeoutError(ParamClientError):
    """A service was available but did not answer within the timeout."""


class ParamFileError(ParamClientError):
    """A parameter file is unreadable or not in ``ros__parameters`` form."""


# --------------------------------------------------------------------------- values


def type_name(param_type: int) -> str:
    """Human name of a ``ParameterType`` constant (as ``ros2 param`` prints it)."""
    return _TYPE_NAMES.get(param_type, f"unknown type {param_type}")


def value_to_python(value: ParameterValue) -> Any:
    """Python value of a ``ParameterValue`` (lists for arrays, ints for bytes, None for NOT_SET).

    rclpy's ``parameter_value_to_python``, except that a byte array comes back as
    ints (rclpy gives ``bytes`` objects, which YAML dumps as binary).
    """
    from rclpy.parameter import parameter_value_to_python

    try:
        out = parameter_value_to_python(value)
    except RuntimeError as exc:
        raise ParamClientError(str(exc)) from None
    if value.type == ParameterType.PARAMETER_BYTE_ARRAY:
        return [b if isinstance(b, int) else ord(b) for b in out]
    return out


def _make(param_type: int, payload: Any) -> ParameterValue:
    value = ParameterValue(type=param_type)
    if param_type == ParameterType.PARAMETER_BYTE_ARRAY:
        payload = [bytes([b]) for b in payload]
    setattr(value, _FIELDS[param_type], payload)
    return value


def value_from_python(obj: Any) -> ParameterValue:
    """``ParameterValue`` for a Python scalar or homogeneous list.

    Mixed int/float lists become double arrays; an empty list becomes an
    (empty) string array, which :func:`coerce_value` retypes to the declared
    array type.  Raises ``ValueError`` for None, mappings and mixed lists.
    """
    if isinstance(obj, bool):
        return _make(ParameterType.PARAMETER_BOOL, obj)
    if isinstance(obj, int):
        return _make(ParameterType.PARAMETER_INTEGER, obj)
    if isinstance(obj, float):
        return _make(ParameterType.PARAMETER_DOUBLE, obj)
    if isinstance(obj, str):
        return _make(ParameterType.PARAMETER_STRING, obj)
    if isinstance(obj, (bytes, bytearray)):
        return _make(ParameterType.PARAMETER_BYTE_ARRAY, list(obj))
    if isinstance(obj, (list, tuple)):
        items = list(obj)
        if not items:
            return _make(ParameterType.PARAMETER_STRING_ARRAY, [])
        if all(isinstance(v, bool) for v in items):
            return _make(ParameterType.PARAMETER_BOOL_ARRAY, items)
        if any(isinstance(v, bool) for v in items):
            raise ValueError(f"cannot mix booleans with other values in {items!r}")
        if all(isinstance(v, int) for v in items):
            return _make(ParameterType.PARAMETER_INTEGER_ARRAY, items)
        if all(isinstance(v, (int, float)) for v in items):
            return _make(ParameterType.PARAMETER_DOUBLE_ARRAY, [float(v) for v in items])
        if all(isinstance(v, str) for v in items):
            return _make(ParameterType.PARAMETER_STRING_ARRAY, items)
        raise ValueError(f"array elements must all be of one type: {items!r}")
    raise ValueError(f"cannot use {type(obj).__name__} value {obj!r} as a parameter value")


def value_from_text(text: str) -> ParameterValue:
    """Parse command-line text as a YAML scalar or list (like ``ros2 param set``).

    Text that is not valid YAML, or YAML that is no scalar/list (a mapping,
    ``null``, a mixed list), is taken as a plain string.
    """
    try:
        obj = yaml.safe_load(text)
    except yaml.YAMLError:
        return _make(ParameterType.PARAMETER_STRING, text)
    if obj is None or isinstance(obj, dict):
        return _make(ParameterType.PARAMETER_STRING, text)
    try:
        return value_from_python(obj)
    except ValueError:
        return _make(ParameterType.PARAMETER_STRING, text)


def coerce_value(
    value: ParameterValue, declared_type: int, raw_text: Optional[str] = None
) -> ParameterValue:
    """Retype ``value`` towards ``declared_type`` where no information is lost.

    integer -> double, integer array -> double array, integer array in 0..255
    -> byte array, empty array -> the declared array type, and (when the
    original ``raw_text`` is given) any scalar -> string and text Python
    reads as a float (``1e3``) -> double.  Anything else is
    returned unchanged; the node then decides (and usually rejects it).
    """
    src = value.type
    if declared_type in (ParameterType.PARAMETER_NOT_SET, src):
        return value
    payload = value_to_python(value)
    if declared_type == ParameterType.PARAMETER_DOUBLE and src == ParameterType.PARAMETER_INTEGER:
        return _make(declared_type, float(payload))
    if declared_type in _ARRAY_TYPES and src in _ARRAY_TYPES and not payload:
        return _make(declared_type, [])
    if (
        declared_type == ParameterType.PARAMETER_DOUBLE_ARRAY
        and src == ParameterType.PARAMETER_INTEGER_ARRAY
    ):
        return _make(declared_type, [float(v) for v in payload])
    if (
        declared_type == ParameterType.PARAMETER_BYTE_ARRAY
        and src == ParameterType.PARAMETER_INTEGER_ARRAY
        and all(0 <= v <= 255 for v in payload)
    ):
        return _make(declared_type, payload)
    if (
        declared_type == ParameterType.PARAMETER_DOUBLE
        and src == ParameterType.PARAMETER_STRING
        and raw_text is not None
    ):
        try:  # YAML 1.1 wants a dot in floats: "1e3" is a string to PyYAML
            return _make(declared_type, float(raw_text))
        except ValueError:
            return value
    if (
        declared_type == ParameterType.PARAMETER_STRING
        and raw_text is not None
        and src not in _ARRAY_TYPES
    ):
        return _make(declared_type, raw_text)
    return value


def values_equal(a: ParameterValue, b: ParameterValue) -> bool:
    """True if both values have the same type and content (NaN == NaN)."""
    if a.type != b.type:
        return False
    pa, pb = value_to_python(a), value_to_python(b)
    if isinstance(pa, float) and isinstance(pb, float):
        return pa == pb or (math.isnan(pa) and math.isnan(pb))
    if isinstance(pa, list) and isinstance(pb, list):
        return len(pa) == len(pb) and all(
            x == y or (isinstance(x, float) and isinstance(y, float) and math.isnan(x) and math.isnan(y))
            for x, y in zip(pa, pb)
        )
    return bool(pa == pb)


# --------------------------------------------------------------------------- names


def resolve_node_name(name: str, namespace: str = "/") -> str:
    """Absolute node name: ``/lff/x`` stays, ``x`` becomes ``<namespace>/x``."""
    name = name.strip()
    full = name if name.startswith("/") else f"{namespace.rstrip('/')}/{name}"
    if not _FULL_NODE_NAME.fullmatch(full):
        raise ParamClientError(f"invalid node name '{name}'")
    return full


# --------------------------------------------------------------------------- files


def nest_parameters(flat: Mapping[str, Any]) -> Dict[str, Any]:
    """Nest ``{"a.b": 1}`` into ``{"a": {"b": 1}}`` like ``ros2 param dump``.

    If a name is both a parameter and a prefix (``a`` and ``a.b``), the longer
    name is kept as a flat dotted key so nothing is lost.
    """
    out: Dict[str, Any] = {}
    for name in sorted(flat):
        parts = name.split(".")
        node = out
        for i, part in enumerate(parts[:-1]):
            child = node.get(part)
            if child is None:
                child = node[part] = {}
            elif not isinstance(child, dict):
                node[".".join(parts[i:])] = flat[name]
                break
            node = child
        else:
            leaf = parts[-1]
            if isinstance(node.get(leaf), dict):
                raise ParamFileError(f"parameter '{name}' collides with a nested group")
            node[leaf] = flat[name]
    return out


def flatten_parameters(nested: Mapping[str, Any], prefix: str = "") -> Dict[str, Any]:
    """Inverse of :func:`nest_parameters`: ``{"a": {"b": 1}}`` -> ``{"a.b": 1}``."""
    out: Dict[str, Any] = {}
    for key, val in nested.items():
        full = f"{prefix}{key}"
        if isinstance(val, dict):
            out.update(flatten_parameters(val, full + "."))
        else:
            out[full] = val
    return out


def _node_key_pattern(key: str) -> "re.Pattern[str]":
    """Regex for a node key of a parameter file (``*`` one token, ``**`` any)."""
    if not key.startswith("/"):
        key = "/" + key
    parts = []
    for token in re.split(r"(\*\*|\*)", key):
        if token == "**":
            parts.append(".*")
        elif token == "*":
            parts.append("[^/]*")
        else:
            parts.append(re.escape(token))
    return re.compile("".join(parts))


def parameters_from_file_dict(
    document: Any, node_name: str, use_wildcard: bool = True
) -> Dict[str, Any]:
    """Flat ``{name: python value}`` for ``node_name`` from a parameter document.

    Keys that match the node exactly win over wildcard keys (``/**``,
    ``/**/name``, ``/lff/*``), which are applied first.
    """
    if not isinstance(document, dict) or not document:
        raise ParamFileError("not a ROS parameter file (expected a mapping of node names)")
    exact: List[str] = []
    wild: List[str] = []
    for key in document:
        if not isinstance(key, str):
            continue
        is_wild = "*" in key
        if is_wild and not use_wildcard:
            continue
        if _node_key_pattern(key).fullmatch(node_name):
            (wild if is_wild else exact).append(key)
    if not exact and not wild:
        keys = ", ".join(str(k) for k in document)
        raise ParamFileError(f"parameter file has no entry for node '{node_name}' (keys: {keys})")
    merged: Dict[str, Any] = {}
    for key in wild + exact:
        entry = document[key]
        if not isinstance(entry, dict) or not isinstance(entry.get("ros__parameters"), dict):
            raise ParamFileError(f"entry '{key}' has no 'ros__parameters' mapping")
        merged.update(flatten_parameters(entry["ros__parameters"]))
    return merged


def read_parameter_file(path: "str | os.PathLike[str]", node_name: str, use_wildcard: bool = True) -> Dict[str, Any]:
    """Read a YAML parameter file and return the flat parameters for ``node_name``."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise ParamFileError(f"cannot read parameter file '{path}': {exc}") from exc
    try:
        document = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ParamFileError(f"parameter file '{path}' is not valid YAML: {exc}") from exc
    return parameters_from_file_dict(document, node_name, use_wildcard)


def dump_document(node_name: str, values: Mapping[str, ParameterValue]) -> Dict[str, Any]:
    """``{node_name: {"ros__parameters": {...nested...}}}`` for ``values``."""
    flat = {name: value_to_python(v) for name, v in values.items()}
    return {node_name: {"ros__parameters": nest_parameters(flat)}}


# --------------------------------------------------------------------------- client


@dataclass(frozen=True)
class SetOutcome:
    """Result of setting one parameter."""

    name: str
    successful: bool
    reason: str = ""
    skipped: bool = False


@dataclass(frozen=True)
class ParameterInfo:
    """One parameter as :meth:`ParameterClient.describe_all` reports it."""

    name: str
    descriptor: ParameterDescriptor
    value: ParameterValue

    @property
    def python_value(self) -> Any:
        """The value as Python (None if not set)."""
        return value_to_python(self.value)


def raise_for_outcomes(outcomes: Iterable[SetOutcome]) -> None:
    """Raise :class:`ParameterRejectedError` for the first failed outcome, if any."""
    for outcome in outcomes:
        if not outcome.successful:
            raise ParameterRejectedError(outcome.name, outcome.reason)


class ParameterClient:
    """Parameter services of one target node, called through ``node``.

    The service calls are :class:`rclpy.parameter_client.AsyncParameterClient`'s
    (``self.async_client``, futures); this class bounds every wait, turns
    answers into the lff errors and results, and adds the per-name fallback.

    ``executor``: an executor this thread may spin ``node`` with.  If None and
    ``node`` has no executor yet, a private ``SingleThreadedExecutor`` is made;
    if ``node`` is already spun elsewhere, calls just wait for their futures.
    """

    def __init__(
        self,
        node: Any,
        target: str,
        *,
        timeout: float = DEFAULT_TIMEOUT,
        executor: Any = None,
    ) -> None:
        from rclpy.parameter_client import AsyncParameterClient

        if timeout <= 0:
            raise ValueError("timeout must be > 0")
        self._node = node
        self.node_name = resolve_node_name(target, node.get_namespace())
        self.timeout = float(timeout)
        self._own_executor = None
        if executor is None and node.executor is None:
            from rclpy.executors import SingleThreadedExecutor

            executor = SingleThreadedExecutor(context=node.context)
            executor.add_node(node)
            self._own_executor = executor
        self._executor = executor
        self.async_client = AsyncParameterClient(node, self.node_name)
        self._ready: set[str] = set()
        self._subscriptions: List[Any] = []

    # -- plumbing -------------------------------------------------------------

    def close(self) -> None:
        """Destroy the service clients, event subscriptions and the private executor, if any."""
        # AsyncParameterClient has no destroy(): destroy the rclpy Clients it holds
        for client in self._service_clients().values():
            try:
                self._node.destroy_client(client)
            except Exception:  # noqa: BLE001 - best effort during teardown
                pass
        for sub in self._subscriptions:
            try:
                self._node.destroy_subscription(sub)
            except Exception:  # noqa: BLE001
                pass
        self._subscriptions.clear()
        if self._own_executor is not None:
            try:
                self._own_executor.remove_node(self._node)
            except Exception:  # noqa: BLE001
                pass
            self._own_executor.shutdown(timeout_sec=1.0)
            self._own_executor = None

    def __enter__(self) -> "ParameterClient":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _service_clients(self) -> Dict[str, Any]:
        """AsyncParameterClient's rclpy Clients by service name (``get_parameters``, ...)."""
        from rclpy.client import Client

        return {
            c.srv_name.rsplit("/", 1)[-1]: c
            for c in vars(self.async_client).values()
            if isinstance(c, Client)
        }

    def wait_for_node(self, service: str = "list_parameters") -> None:
        """Raise :class:`NodeNotFoundError` unless the node's ``service`` appears in time.

        Polls that one service's readiness every 20 ms.  rclpy's
        ``wait_for_services`` sleeps in 0.25 s steps, ignores a shut-down context
        and waits for all six services, and each extra one is one more chance of
        a late DDS discovery (see docs/param_cli.md).
        """
        if service in self._ready:
            return
        client = self._service_clients().get(service)
        is_ready = client.service_is_ready if client is not None else self.async_client.services_are_ready
        deadline = time.monotonic() + self.timeout
        context = self._node.context
        while not is_ready():
            if not context.ok():
                raise ParamClientError("ROS context was shut down")
            if time.monotonic() >= deadline:
                raise NodeNotFoundError(self.node_name, self.timeout)
            if self._executor is not None:
                self._executor.spin_once(timeout_sec=_POLL_S)
            else:
                time.sleep(_POLL_S)
        self._ready.add(service)

    def _call(self, service: str, start: Callable[[], Any]) -> Any:
        """Wait for the services, start one AsyncParameterClient call, wait (bounded) for its answer."""
        self.wait_for_node(service)
        future = start()
        if self._executor is not None:
            self._executor.spin_until_future_complete(future, timeout_sec=self.timeout)
        else:
            done = threading.Event()
            future.add_done_callback(lambda _f: done.set())
            done.wait(self.timeout)
        if not future.done():
            future.cancel()  # rclpy drops the pending request of a cancelled future
            if not self._node.context.ok():
                raise ParamClientError("ROS context was shut down")
            raise ServiceTimeoutError(
                f"{self.node_name}/{service} did not answer within {self.timeout:.1f} s"
            )
        exc = future.exception()
        if exc is not None:
            raise ParamClientError(f"{self.node_name}/{service} failed: {exc}") from exc
        return future.result()

    # -- services -------------------------------------------------------------

    def list_parameters(self, prefixes: Iterable[str] = (), depth: int = 0) -> List[str]:
        """Sorted parameter names (``depth`` 0 = recursive)."""
        res = self._call(
            "list_parameters", lambda: self.async_client.list_parameters(list(prefixes), depth)
        )
        return sorted(res.result.names)

    def _per_name(
        self, names: List[str], fetch: Callable[[List[str]], List[Any]], missing: Callable[[Any], bool]
    ) -> List[Any]:
        """Batch fetch; on a short answer find the culprits one by one."""
        items = fetch(names) if names else []
        if len(items) == len(names) and not any(missing(i) for i in items):
            return items
        absent = []
        for name in names:
            single = fetch([name])
            if len(single) != 1 or missing(single[0]):
                absent.append(name)
        if not absent:  # raced with a declaration: try the batch once more
            items = fetch(names)
            if len(items) == len(names):
                return items
            absent = list(names)
        raise ParameterNotFoundError(self.node_name, absent)

    def _get_raw(self, names: List[str]) -> List[ParameterValue]:
        return list(self._call("get_parameters", lambda: self.async_client.get_parameters(names)).values)

    def get_values(self, names: Sequence[str]) -> Dict[str, ParameterValue]:
        """Values by name; :class:`ParameterNotFoundError` if any is undeclared or not set."""
        names = list(names)
        values = self._per_name(
            names, self._get_raw, lambda v: v.type == ParameterType.PARAMETER_NOT_SET
        )
        return dict(zip(names, values))

    def get_value(self, name: str) -> ParameterValue:
        """Value of one parameter."""
        return self.get_values([name])[name]

    def get_types(self, names: Sequence[str]) -> Dict[str, int]:
        """``ParameterType`` by name; :class:`ParameterNotFoundError` if undeclared."""
        names = list(names)

        def fetch(n: List[str]) -> List[int]:
            return list(
                self._call("get_parameter_types", lambda: self.async_client.get_parameter_types(n)).types
            )

        types = self._per_name(names, fetch, lambda t: t == ParameterType.PARAMETER_NOT_SET)
        return dict(zip(names, types))

    def describe(self, names: Sequence[str]) -> Dict[str, ParameterDescriptor]:
        """Descriptors by name; :class:`ParameterNotFoundError` if undeclared."""
        names = list(names)

        def fetch(n: List[str]) -> List[ParameterDescriptor]:
            return list(
                self._call(
                    "describe_parameters", lambda: self.async_client.describe_parameters(n)
                ).descriptors
            )

        descs = self._per_name(
            names, fetch, lambda d: d.type == ParameterType.PARAMETER_NOT_SET and not d.name
        )
        return dict(zip(names, descs))

    def _outcomes(self, params: List[ParameterMsg], results: List[SetParametersResult]) -> List[SetOutcome]:
        if len(results) != len(params):
            raise ParamClientError(
                f"{self.node_name}/set_parameters answered {len(results)} results for {len(params)} parameters"
            )
        return [SetOutcome(p.name, bool(r.successful), r.reason) for p, r in zip(params, results)]

    def set_parameters(self, params: Sequence[ParameterMsg]) -> List[SetOutcome]:
        """One ``set_parameters`` call; one outcome per parameter (node's reasons)."""
        params = list(params)
        res = self._call("set_parameters", lambda: self.async_client.set_parameters(params))
        return self._outcomes(params, list(res.results))

    def set_parameters_atomically(self, params: Sequence[ParameterMsg]) -> SetOutcome:
        """One ``set_parameters_atomically`` call: all or nothing."""
        params = list(params)
        res = self._call(
            "set_parameters_atomically", lambda: self.async_client.set_parameters_atomically(params)
        )
        names = ", ".join(p.name for p in params)
        return SetOutcome(names, bool(res.result.successful), res.result.reason)

    def delete_parameters(self, names: Sequence[str]) -> List[SetOutcome]:
        """Undeclare parameters (only dynamically typed ones can be); one outcome per name."""
        names = list(names)
        res = self._call("set_parameters", lambda: self.async_client.delete_parameters(names))
        return self._outcomes([ParameterMsg(name=n) for n in names], list(res.results))

    def on_parameter_event(self, callback: Callable[[Any], None], *, all_nodes: bool = False) -> Any:
        """Subscribe to ``/parameter_events`` (``rcl_interfaces/msg/ParameterEvent``).

        ``callback(event)`` gets only this node's events unless ``all_nodes``.  It
        runs in the thread that spins the executor (for a :class:`ParamSession`:
        during its calls and :meth:`ParamSession.spin_once`).  The subscription is
        destroyed by :meth:`close`.
        """
        if all_nodes:
            handler = callback
        else:
            def handler(event: Any) -> None:
                if event.node == self.node_name:
                    callback(event)

        sub = self.async_client.on_parameter_event(handler)
        self._subscriptions.append(sub)
        return sub

    # -- high level -----------------------------------------------------------

    def _declared_types(self, names: Sequence[str]) -> Dict[str, int]:
        """Types of the declared ones among ``names`` (undeclared are left out)."""
        try:
            return self.get_types(names)
        except ParameterNotFoundError as exc:
            rest = [n for n in names if n not in exc.names]
            return self.get_types(rest) if rest else {}

    def build_parameters(
        self, values: Mapping[str, "ParameterValue | str"], *, from_text: bool = False
    ) -> Tuple[List[ParameterMsg], Dict[str, int]]:
        """Parameter messages with values coerced to the declared types.

        ``values`` holds ParameterValues, or command-line strings when
        ``from_text``.  Also returns the declared types found (undeclared
        names are missing from that dict).
        """
        declared = self._declared_types(list(values))
        msgs = []
        for name, raw in values.items():
            if from_text:
                assert isinstance(raw, str)
                value = value_from_text(raw)
                text: Optional[str] = raw
            else:
                assert isinstance(raw, ParameterValue)
                value, text = raw, None
            if name in declared:
                value = coerce_value(value, declared[name], text)
            msgs.append(ParameterMsg(name=name, value=value))
        return msgs, declared

    def set_from_text(
        self, pairs: Mapping[str, str], *, atomic: bool = False
    ) -> Tuple[List[SetOutcome], Dict[str, int]]:
        """Set parameters from command-line text (YAML), coercing to declared types."""
        msgs, declared = self.build_parameters(pairs, from_text=True)
        if atomic:
            outcome = self.set_parameters_atomically(msgs)
            return [SetOutcome(m.name, outcome.successful, outcome.reason) for m in msgs], declared
        return self.set_parameters(msgs), declared

    def dump(self) -> Dict[str, Any]:
        """All parameters as a ``{node: {ros__parameters: {...}}}`` document."""
        names = self.list_parameters()
        if not names:
            return dump_document(self.node_name, {})
        # one batch call: declared-but-unset parameters come back NOT_SET and are left out, like
        # `ros2 param dump` does (get_values would treat them as missing)
        raw = self._get_raw(names)
        if len(raw) != len(names):  # a parameter was undeclared meanwhile: per-name path
            return dump_document(self.node_name, self.get_values(names))
        values = {n: v for n, v in zip(names, raw) if v.type != ParameterType.PARAMETER_NOT_SET}
        return dump_document(self.node_name, values)

    def describe_all(self, prefixes: Iterable[str] = ()) -> Dict[str, "ParameterInfo"]:
        """Every parameter (under ``prefixes``) with its descriptor and current value.

        What a console needs to build its widgets: ranges, read_only, type and
        value of each name, in three calls (list, describe, get).  A declared but
        unset parameter has a ``PARAMETER_NOT_SET`` value.  Names undeclared
        between the calls are left out.
        """
        names = self.list_parameters(prefixes)
        if not names:
            return {}
        descs = self._call("describe_parameters", lambda: self.async_client.describe_parameters(names))
        values = self._get_raw(names)
        if len(descs.descriptors) != len(names) or len(values) != len(names):
            descs_by = self._declared_descriptors(names)
            names = [n for n in names if n in descs_by]
            got = dict(zip(names, self._get_raw(names)))
            if len(got) != len(names):
                # rclpy answers a get of several names with nothing at all when one of them is declared but
                # uninitialised (a statically typed parameter without a value): ask one by one
                for n in names:
                    one = self._get_raw([n])
                    if one:
                        got[n] = one[0]
            return {n: ParameterInfo(n, descs_by[n], got.get(n, ParameterValue())) for n in names}
        return {
            n: ParameterInfo(n, d, v) for n, d, v in zip(names, descs.descriptors, values)
        }

    def _declared_descriptors(self, names: Sequence[str]) -> Dict[str, ParameterDescriptor]:
        try:
            return self.describe(names)
        except ParameterNotFoundError as exc:
            rest = [n for n in names if n not in exc.names]
            return self.describe(rest) if rest else {}

    def load(
        self,
        flat: Mapping[str, Any],
        *,
        atomic: bool = False,
        skip_unchanged_read_only: bool = True,
    ) -> List[SetOutcome]:
        """Set ``{name: python value}`` (from a parameter file).

        Values are coerced to the declared types.  Read-only parameters whose
        value already equals the file's are skipped (so a dump loads back
        cleanly); everything else goes to the node, which decides.
        Unconvertible values are reported as failed and not sent.
        """
        outcomes: Dict[str, SetOutcome] = {}
        wanted: Dict[str, ParameterValue] = {}
        for name, obj in flat.items():
            try:
                wanted[name] = value_from_python(obj)
            except ValueError as exc:
                outcomes[name] = SetOutcome(name, False, f"cannot convert value: {exc}")
        if atomic and outcomes:
            for name in wanted:
                outcomes[name] = SetOutcome(name, False, "not sent: the file has unconvertible values")
            wanted = {}
        if not wanted:
            return [outcomes[n] for n in flat]
        msgs, declared = self.build_parameters(wanted)
        to_send = msgs
        if skip_unchanged_read_only and declared:
            try:
                descs = self.describe([n for n in wanted if n in declared])
            except ParameterNotFoundError:
                descs = {}
            read_only = [n for n, d in descs.items() if d.read_only]
            if read_only:
                current = self.get_values(read_only)
                unchanged = {
                    m.name
                    for m in msgs
                    if m.name in current and values_equal(current[m.name], m.value)
                }
                for name in unchanged:
                    outcomes[name] = SetOutcome(name, True, "read-only, unchanged", skipped=True)
                to_send = [m for m in msgs if m.name not in unchanged]
        if to_send:
            if atomic:
                res = self.set_parameters_atomically(to_send)
                for m in to_send:
                    outcomes[m.name] = SetOutcome(m.name, res.successful, res.reason)
            else:
                for outcome in self.set_parameters(to_send):
                    outcomes[outcome.name] = outcome
        return [outcomes[n] for n in flat]


class ParamSession:
    """Private rclpy context + hidden short-lived node + executor.

    ``ros_args`` are the arguments after ``--ros-args`` (with or without that
    flag); they go to ``rclpy.init``, as does ``domain_id`` (None: from
    ``ROS_DOMAIN_ID``).  Everything is shut down on exit.

    A session belongs to one thread: its calls spin its executor, and event
    callbacks run in whichever of its calls (or :meth:`spin_once`) is spinning.
    """

    def __init__(
        self,
        ros_args: Sequence[str] = (),
        *,
        timeout: float = DEFAULT_TIMEOUT,
        node_name: Optional[str] = None,
        domain_id: Optional[int] = None,
    ) -> None:
        self._ros_args = list(ros_args)
        self._domain_id = domain_id
        self.timeout = timeout
        self.node_name = node_name or f"_lff_param_{os.getpid()}_{uuid.uuid4().hex[:8]}"
        self.context: Any = None
        self.node: Any = None
        self.executor: Any = None
        self._clients: List[ParameterClient] = []

    def __enter__(self) -> "ParamSession":
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def open(self) -> None:
        """Initialise the context, create the node and the executor."""
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node

        args = ["lff-param"]
        if self._ros_args:
            if self._ros_args[0] != "--ros-args":
                args.append("--ros-args")
            args.extend(self._ros_args)
        self.context = Context()
        try:
            rclpy.init(args=args, context=self.context, domain_id=self._domain_id)
            self.node = Node(
                self.node_name,
                context=self.context,
                start_parameter_services=False,
                enable_rosout=False,
            )
            self.executor = SingleThreadedExecutor(context=self.context)
            self.executor.add_node(self.node)
        except Exception:
            self.close()
            raise

    def client(self, target: str) -> ParameterClient:
        """A :class:`ParameterClient` for ``target`` (absolute or relative node name)."""
        if self.node is None:
            raise ParamClientError("session is not open")
        client = ParameterClient(self.node, target, timeout=self.timeout, executor=self.executor)
        self._clients.append(client)
        return client

    def spin_once(self, timeout_sec: float = 0.0) -> None:
        """Run pending callbacks (parameter events) for up to ``timeout_sec``; call from the session's thread."""
        if self.executor is None:
            raise ParamClientError("session is not open")
        self.executor.spin_once(timeout_sec=timeout_sec)

    def close(self) -> None:
        """Destroy clients, node and executor; shut the context down."""
        for client in self._clients:
            client.close()
        self._clients.clear()
        if self.executor is not None:
            try:
                self.executor.shutdown(timeout_sec=1.0)
            except Exception:  # noqa: BLE001 - best effort during teardown
                pass
            self.executor = None
        if self.node is not None:
            try:
                self.node.destroy_node()
            except Exception:  # noqa: BLE001
                pass
            self.node = None
        if self.context is not None:
            try:
                if self.context.ok():
                    self.context.shutdown()
            except Exception:  # noqa: BLE001
                pass
            self.context = None
