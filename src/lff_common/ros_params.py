"""ROS side of the parameter specs: declare every :class:`~lff_common.paramspec.ParamSpec` of a node with
a full ``ParameterDescriptor``, read the values back, and keep a validated parameter *snapshot* that
live changes replace atomically.

Division of labour with rclpy (no check is done twice):
- rclpy checks the type (static typing), ``read_only`` and the ``FloatingPointRange``/``IntegerRange`` of
  the descriptor before any callback runs.
- :class:`ParamSnapshot` checks what a descriptor cannot say: string choices, finite numbers, and the
  node's cross-parameter constraints (its ``build`` function constructs the core dataclasses, which raise
  ``ValueError`` with a reason). A rejected batch leaves every value and the snapshot unchanged.
- Convenience: an INTEGER given for a double parameter (``-p rate_hz:=1000``, ``rate_hz: 1000`` in YAML,
  ``ros2 param set ... 2``) is converted to DOUBLE instead of failing the static type check.

The control loop reads ``snapshot.current`` once per tick (one reference read), so a change is applied
at the next tick boundary and never in the middle of a step.
"""

from __future__ import annotations

import math
import sys
import threading
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter

from .paramspec import ParamSpec, Value

__all__ = [
    "PARAMETER_TYPES",
    "descriptor_for",
    "declare_specs",
    "read_values",
    "Snapshot",
    "ParamSnapshot",
]

T = TypeVar("T")

PARAMETER_TYPES: dict[str, Parameter.Type] = {
    "bool": Parameter.Type.BOOL,
    "int": Parameter.Type.INTEGER,
    "double": Parameter.Type.DOUBLE,
    "string": Parameter.Type.STRING,
    "string_array": Parameter.Type.STRING_ARRAY,
    "integer_array": Parameter.Type.INTEGER_ARRAY,
    "double_array": Parameter.Type.DOUBLE_ARRAY,
}
_INT64 = (-(2**63), 2**63 - 1)


def descriptor_for(spec: ParamSpec) -> ParameterDescriptor:
    """Descriptor of one spec: description with unit (and choices), type, range, read_only."""
    kind = PARAMETER_TYPES[spec.kind]
    d = ParameterDescriptor(
        name=spec.name, type=kind.value, description=spec.full_description(), read_only=spec.read_only
    )
    if spec.choices:
        d.additional_constraints = "one of: " + ", ".join(spec.choices)
    if spec.min is not None or spec.max is not None:
        if kind == Parameter.Type.DOUBLE:
            lo = -sys.float_info.max if spec.min is None else float(spec.min)
            hi = sys.float_info.max if spec.max is None else float(spec.max)
            d.floating_point_range = [FloatingPointRange(from_value=lo, to_value=hi, step=0.0)]
        elif kind == Parameter.Type.INTEGER:
            lo = _INT64[0] if spec.min is None else int(spec.min)
            hi = _INT64[1] if spec.max is None else int(spec.max)
            d.integer_range = [IntegerRange(from_value=lo, to_value=hi, step=1)]
    return d


def _coerce(spec: ParamSpec | None, param: Parameter) -> Parameter:
    """INTEGER -> DOUBLE (and int lists -> double lists) where the spec is a double."""
    if spec is None:
        return param
    if spec.kind == "double" and param.type_ == Parameter.Type.INTEGER:
        return Parameter(param.name, Parameter.Type.DOUBLE, float(param.value))
    if spec.kind == "double_array" and param.type_ == Parameter.Type.INTEGER_ARRAY:
        return Parameter(param.name, Parameter.Type.DOUBLE_ARRAY, [float(x) for x in param.value])
    return param


def declare_specs(node: Node, specs: Iterable[ParamSpec]) -> dict[str, Value]:
    """Declare every spec on ``node`` (overrides from ``--ros-args``/params files/``parameter_overrides``
    apply) and return the resulting values. rclpy raises on an out-of-range or wrongly typed override."""
    specs = list(specs)
    overrides = getattr(node, "_parameter_overrides", None)
    if isinstance(overrides, dict):  # rclpy keeps the overrides here until they are declared
        for spec in specs:
            if spec.name in overrides:
                overrides[spec.name] = _coerce(spec, overrides[spec.name])
    for spec in specs:
        default: Any = spec.default
        if isinstance(default, list) and not default:
            default = PARAMETER_TYPES[spec.kind]  # typed but empty
        node.declare_parameter(spec.name, default, descriptor_for(spec))
    return read_values(node, specs)


def read_values(node: Node, specs: Iterable[ParamSpec]) -> dict[str, Value]:
    out: dict[str, Value] = {}
    for spec in specs:
        try:
            value = node.get_parameter(spec.name).value
        except ParameterUninitializedException:  # typed but unset (an empty list default)
            out[spec.name] = []
            continue
        if isinstance(value, (list, tuple)) or type(value).__name__ == "array":
            value = list(value)
        out[spec.name] = value
    return out


@dataclass(frozen=True)
class Snapshot(Generic[T]):
    """One consistent parameter set: the flat values and what the node built from them."""

    values: Mapping[str, Value]
    built: T
    version: int = 0


class ParamSnapshot(Generic[T]):
    """Declares ``specs`` on ``node``, builds the first snapshot (raising ``ValueError`` on an
    inconsistent start-up configuration), and installs the parameter callbacks that validate a live
    batch (``build(values)`` must raise ``ValueError`` with a reason to reject) and swap the snapshot.

    ``on_change(old, new, changed_names)`` runs after a swap (for logging, once per change).
    """

    def __init__(
        self,
        node: Node,
        specs: Iterable[ParamSpec],
        build: Callable[[Mapping[str, Value]], T],
        on_change: Callable[[Snapshot[T], Snapshot[T], list[str]], None] | None = None,
    ) -> None:
        self._node = node
        self._specs = {s.name: s for s in specs}
        self._build = build
        self._on_change = on_change
        self._lock = threading.Lock()
        self._pending: tuple[tuple[tuple[str, Any], ...], Snapshot[T]] | None = None
        values = declare_specs(node, self._specs.values())
        try:
            built = build(values)
        except ValueError as exc:
            raise ValueError(f"{node.get_name()}: inconsistent parameters: {exc}") from exc
        self._current: Snapshot[T] = Snapshot(values, built, 0)
        self.rejections = 0
        self.last_rejection = ""
        node.add_pre_set_parameters_callback(self._pre_set)
        node.add_on_set_parameters_callback(self._on_set)
        node.add_post_set_parameters_callback(self._post_set)

    @property
    def current(self) -> Snapshot[T]:
        """The snapshot in force (read once per tick)."""
        return self._current

    @property
    def specs(self) -> Mapping[str, ParamSpec]:
        return self._specs

    # ---------------------------------------------------------------- rclpy callbacks
    def _pre_set(self, params: list[Parameter]) -> list[Parameter]:
        return [_coerce(self._specs.get(p.name), p) for p in params]

    def _check_one(self, spec: ParamSpec, value: Any) -> str | None:
        # rclpy has checked the type and the numeric range; left: choices and finiteness
        if spec.choices and value not in spec.choices:
            return f"{spec.name}: {value!r} is not one of {', '.join(spec.choices)}"
        if isinstance(value, float) and not math.isfinite(value):
            return f"{spec.name}: must be finite, got {value!r}"
        return None

    def _reject(self, reason: str) -> SetParametersResult:
        self.rejections += 1
        self.last_rejection = reason
        self._node.get_logger().warning(f"parameter change rejected: {reason}")
        return SetParametersResult(successful=False, reason=reason)

    def _on_set(self, params: list[Parameter]) -> SetParametersResult:
        with self._lock:
            base = self._current
            values = dict(base.values)
            for p in params:
                spec = self._specs.get(p.name)
                if spec is None:
                    continue  # not ours (e.g. use_sim_time): rclpy handles it
                value = list(p.value) if isinstance(p.value, (list, tuple)) or type(p.value).__name__ == "array" else p.value
                problem = self._check_one(spec, value)
                if problem:
                    return self._reject(problem)
                values[p.name] = value
            try:
                built = self._build(values)
            except ValueError as exc:
                return self._reject(str(exc))
            key = tuple((p.name, _hashable(p.value)) for p in params)
            self._pending = (key, Snapshot(values, built, base.version + 1))
        return SetParametersResult(successful=True)

    def _post_set(self, params: list[Parameter]) -> None:
        """Swap in the snapshot validated for exactly this batch (rclpy stored the values by now)."""
        key = tuple((p.name, _hashable(p.value)) for p in params)
        with self._lock:
            pending, self._pending = self._pending, None
            if pending is None or pending[0] != key:
                return
            old, new = self._current, pending[1]
            self._current = new
        changed = [name for name in new.values if new.values[name] != old.values.get(name)]
        if changed and self._on_change is not None:
            self._on_change(old, new, changed)


def _hashable(value: Any) -> Any:
    if isinstance(value, (list, tuple)) or type(value).__name__ == "array":
        return tuple(value)
    return value
