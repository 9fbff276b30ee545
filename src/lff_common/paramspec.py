"""ROS-free parameter specifications shared by the nodes, the offline simulation and the docs.

A :class:`ParamSpec` says everything about one ROS parameter (name, default, type, unit, range, live or
read-only). Nodes declare their parameters from these tables (with a ``ParameterDescriptor``), the
offline experiment reads the same YAML through them, and the README's parameter tables are generated
from them, so the three cannot drift apart.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

__all__ = ["ParamSpec", "ParamValueError", "resolve", "validate_value", "markdown_table"]

Scalar = bool | int | float | str
Value = Scalar | list[str] | list[float] | list[int]


class ParamValueError(ValueError):
    """A parameter value is of the wrong type, out of range, or unknown."""


@dataclass(frozen=True)
class ParamSpec:
    name: str
    default: Value
    description: str
    unit: str = ""
    min: float | None = None
    max: float | None = None
    read_only: bool = False
    choices: tuple[str, ...] = ()
    type_hint: str = ""  # explicit kind where the default cannot tell (an empty list)

    @property
    def kind(self) -> str:
        if self.type_hint:
            return self.type_hint
        d = self.default
        if isinstance(d, bool):
            return "bool"
        if isinstance(d, int):
            return "int"
        if isinstance(d, float):
            return "double"
        if isinstance(d, str):
            return "string"
        if isinstance(d, list) and all(isinstance(x, str) for x in d):
            return "string_array"
        if isinstance(d, list) and all(isinstance(x, int) and not isinstance(x, bool) for x in d) and d:
            return "integer_array"
        return "double_array"

    def full_description(self) -> str:
        unit = f" [{self.unit}]" if self.unit else ""
        choices = f" One of: {', '.join(self.choices)}." if self.choices else ""
        return f"{self.description}{unit}.{choices}"


def validate_value(spec: ParamSpec, value: Any) -> Value:
    """Coerce and check ``value`` against ``spec``; raises :class:`ParamValueError` with a reason."""
    kind = spec.kind
    if kind == "bool":
        if not isinstance(value, bool):
            raise ParamValueError(f"{spec.name}: expected a bool, got {value!r}")
        return value
    if kind in ("int", "double"):
        if isinstance(value, str):
            # YAML 1.1 reads 1e-5 (no dot) as a string; rcl's parser reads it as a double
            try:
                value = float(value) if kind == "double" else int(value)
            except ValueError:
                raise ParamValueError(f"{spec.name}: expected a number, got {value!r}") from None
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParamValueError(f"{spec.name}: expected a number, got {value!r}")
        if kind == "int" and not float(value).is_integer():
            raise ParamValueError(f"{spec.name}: expected an integer, got {value!r}")
        number: float | int = int(value) if kind == "int" else float(value)
        if not math.isfinite(number):
            raise ParamValueError(f"{spec.name}: must be finite, got {value!r}")
        if spec.min is not None and number < spec.min:
            raise ParamValueError(f"{spec.name}: {number} is below the minimum {spec.min} {spec.unit}".rstrip())
        if spec.max is not None and number > spec.max:
            raise ParamValueError(f"{spec.name}: {number} is above the maximum {spec.max} {spec.unit}".rstrip())
        return number
    if kind == "string":
        if not isinstance(value, str):
            raise ParamValueError(f"{spec.name}: expected a string, got {value!r}")
        if spec.choices and value not in spec.choices:
            raise ParamValueError(f"{spec.name}: {value!r} is not one of {', '.join(spec.choices)}")
        return value
    if not isinstance(value, (list, tuple)):
        raise ParamValueError(f"{spec.name}: expected a list, got {value!r}")
    if kind == "string_array":
        if not all(isinstance(x, str) for x in value):
            raise ParamValueError(f"{spec.name}: expected a list of strings")
        return list(value)
    if not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in value):
        raise ParamValueError(f"{spec.name}: expected a list of finite numbers")
    if kind == "integer_array":
        bad = [x for x in value if not float(x).is_integer()]
        if bad:  # as the scalar int kind: 3.5 is refused, not truncated to 3
            raise ParamValueError(f"{spec.name}: expected a list of integers, got {bad[0]!r}")
        return [int(x) for x in value]
    return [float(x) for x in value]


def resolve(specs: Iterable[ParamSpec], overrides: Mapping[str, Any] | None = None, *, strict: bool = True) -> dict[str, Value]:
    """Defaults of ``specs`` updated with ``overrides`` (validated). Unknown keys raise when ``strict``."""
    table = {s.name: s for s in specs}
    values: dict[str, Value] = {name: s.default for name, s in table.items()}
    for key, value in (overrides or {}).items():
        if key not in table:
            if strict:
                close = [n for n in table if n.split(".")[-1] == key.split(".")[-1]]
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                raise ParamValueError(f"unknown parameter {key!r}{hint}")
            continue
        values[key] = validate_value(table[key], value)
    return values


def markdown_table(specs: Iterable[ParamSpec]) -> str:
    """README table: name, type, unit, default, range, live."""
    rows = ["| name | type | unit | default | range | live | description |", "|---|---|---|---|---|---|---|"]
    for s in specs:
        if s.choices:
            rng = " / ".join(s.choices)
        elif s.min is not None or s.max is not None:
            lo = "-inf" if s.min is None else f"{s.min:g}"
            hi = "inf" if s.max is None else f"{s.max:g}"
            rng = f"{lo} .. {hi}"
        else:
            rng = ""
        default = s.default if not isinstance(s.default, list) else "[" + ", ".join(map(str, s.default)) + "]"
        rows.append(
            f"| `{s.name}` | {s.kind} | {s.unit} | `{default}` | {rng} | {'no' if s.read_only else 'yes'} | {s.description} |"
        )
    return "\n".join(rows)
