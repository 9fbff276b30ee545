"""Loading and checking the graph configuration: one YAML in ``ros__parameters`` form holding every
node's parameters (``config/lff.yaml``), validated against the nodes' ROS-free parameter specs before
anything starts."""

from __future__ import annotations

import copy
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import yaml

from lff_channel.params import CHANNEL_PARAMS
from lff_common.paramspec import ParamSpec, ParamValueError, Value, resolve
from lff_master.params import MASTER_CONTROLLER_PARAMS, MASTER_DEVICE_SIM_PARAMS
from lff_slave.params import SLAVE_PARAMS

__all__ = [
    "ConfigError",
    "NODE_SPECS",
    "DEFAULT_CONFIG",
    "flatten",
    "load_config_file",
    "resolve_graph",
    "apply_sets",
    "to_ros_yaml",
]

REPO_CONFIG = Path(__file__).resolve().parents[2] / "config"
DEFAULT_CONFIG = REPO_CONFIG / "lff.yaml"

NODE_SPECS: dict[str, list[ParamSpec]] = {
    "master_controller": MASTER_CONTROLLER_PARAMS,
    "master_device_sim": MASTER_DEVICE_SIM_PARAMS,
    "channel": CHANNEL_PARAMS,
    "slave": SLAVE_PARAMS,
}


class ConfigError(ValueError):
    """The configuration file is missing, malformed, or has unknown or out-of-range values."""


def flatten(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested YAML maps to dotted ROS parameter names."""
    out: dict[str, Any] = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten(value, name + "."))
        else:
            out[name] = value
    return out


def _node_key(key: str) -> str:
    return key.strip("/").split("/")[-1]


def load_config_file(path: str | Path) -> dict[str, dict[str, Any]]:
    """Read a ``ros__parameters`` YAML into {node_name: {param: value}} (not yet validated)."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"config file {p} does not exist")
    try:
        doc = yaml.safe_load(p.read_text())
    except yaml.YAMLError as exc:
        raise ConfigError(f"{p}: not valid YAML: {exc}") from exc
    if doc is None:
        return {}
    if not isinstance(doc, Mapping):
        raise ConfigError(f"{p}: expected a map of node names")
    out: dict[str, dict[str, Any]] = {}
    for key, body in doc.items():
        if not isinstance(body, Mapping) or "ros__parameters" not in body:
            raise ConfigError(f"{p}: node {key!r} has no ros__parameters section")
        out[_node_key(str(key))] = flatten(body["ros__parameters"] or {})
    return out


def resolve_graph(overrides: Mapping[str, Mapping[str, Any]], nodes: Iterable[str] | None = None) -> dict[str, dict[str, Value]]:
    """Validated parameter values of every node (defaults + overrides); unknown nodes/keys raise."""
    unknown_nodes = set(overrides) - set(NODE_SPECS) - {"lff_recorder", "bringup"}
    if unknown_nodes:
        raise ConfigError(f"unknown node(s) in config: {', '.join(sorted(unknown_nodes))}; known: {', '.join(NODE_SPECS)}")
    out: dict[str, dict[str, Value]] = {}
    for node in nodes or NODE_SPECS:
        try:
            out[node] = resolve(NODE_SPECS[node], overrides.get(node, {}), strict=True)
        except ParamValueError as exc:
            raise ConfigError(f"{node}: {exc}") from exc
    return out


def _parse_scalar(text: str) -> Any:
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return text


def apply_sets(config: Mapping[str, Mapping[str, Any]], sets: Iterable[str]) -> dict[str, dict[str, Any]]:
    """Apply ``node.param=value`` overrides (value parsed as YAML)."""
    out = {k: dict(v) for k, v in copy.deepcopy(dict(config)).items()}
    for item in sets:
        if "=" not in item or "." not in item.split("=", 1)[0]:
            raise ConfigError(f"--set expects node.param=value, got {item!r}")
        key, text = item.split("=", 1)
        node, name = key.split(".", 1)
        if node not in NODE_SPECS:
            raise ConfigError(f"--set {item!r}: unknown node {node!r}; known: {', '.join(NODE_SPECS)}")
        out.setdefault(node, {})[name] = _parse_scalar(text)
    return out


def to_ros_yaml(values: Mapping[str, Mapping[str, Any]]) -> str:
    """{node: {dotted: value}} back to a ``ros__parameters`` YAML document (nested by dots)."""
    doc: dict[str, Any] = {}
    for node, params in values.items():
        tree: dict[str, Any] = {}
        for name, value in params.items():
            parts = name.split(".")
            cur = tree
            for part in parts[:-1]:
                cur = cur.setdefault(part, {})
            cur[parts[-1]] = value
        doc[node] = {"ros__parameters": tree}
    return yaml.safe_dump(doc, sort_keys=False)
