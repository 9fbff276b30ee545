"""``lff-param``: get, set, describe, dump and load parameters of any ROS 2 node.

Mirrors ``ros2 param`` (which needs an apt-installed ROS 2) through the
standard ``rcl_interfaces`` parameter services, see
:mod:`lff_bringup.params.client`.  Arguments after ``--ros-args`` go to
``rclpy.init``.  Exit codes: 0 success, 1 usage/file/other error, 2 node not
found, 3 unknown parameter, 4 the node rejected a set, 5 a service did not
answer in time, 130 interrupted.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any, Callable, Dict, List, NoReturn, Optional, Sequence, Tuple

import yaml

from lff_bringup.params.client import (
    DEFAULT_TIMEOUT,
    NodeNotFoundError,
    ParamClientError,
    ParameterClient,
    ParameterNotFoundError,
    ParamSession,
    ServiceTimeoutError,
    SetOutcome,
    read_parameter_file,
    type_name,
    value_to_python,
)

__all__ = [
    "EXIT_OK",
    "EXIT_ERROR",
    "EXIT_NODE_NOT_FOUND",
    "EXIT_PARAM_NOT_FOUND",
    "EXIT_REJECTED",
    "EXIT_TIMEOUT",
    "EXIT_INTERRUPTED",
    "split_ros_args",
    "build_parser",
    "format_get",
    "format_yaml_value",
    "main",
]

EXIT_OK = 0
EXIT_ERROR = 1
EXIT_NODE_NOT_FOUND = 2
EXIT_PARAM_NOT_FOUND = 3
EXIT_REJECTED = 4
EXIT_TIMEOUT = 5
EXIT_INTERRUPTED = 130

_GET_LABELS = {
    "boolean": "Boolean value is:",
    "integer": "Integer value is:",
    "double": "Double value is:",
    "string": "String value is:",
    "byte array": "Byte values are:",
    "boolean array": "Boolean values are:",
    "integer array": "Integer values are:",
    "double array": "Double values are:",
    "string array": "String values are:",
}


class _UsageError(Exception):
    """Raised instead of argparse's ``exit(2)`` so that 2 keeps meaning 'node not found'."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        self.print_usage(sys.stderr)
        print(f"{self.prog}: error: {message}", file=sys.stderr)
        raise _UsageError(message)


def split_ros_args(argv: Sequence[str]) -> Tuple[List[str], List[str]]:
    """Split ``argv`` into (user args, ROS args); ROS args run from ``--ros-args`` to ``--``."""
    user: List[str] = []
    ros: List[str] = []
    in_ros = False
    for arg in argv:
        if arg == "--ros-args":
            in_ros = True
            ros.append(arg)
        elif in_ros and arg == "--":
            in_ros = False
        elif in_ros:
            ros.append(arg)
        else:
            user.append(arg)
    return user, ros


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: '{text}'") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a positive finite number of seconds: '{text}'")
    return value


def format_yaml_value(value: Any) -> str:
    """One-line YAML of a value (``1.4``, ``[1, 2]``, ``'1.0'`` for such a string)."""
    text = yaml.safe_dump(value, default_flow_style=True, width=1 << 30).rstrip("\n")
    if text.endswith("\n..."):
        text = text[: -len("\n...")]
    return text


def format_get(type_label: str, value: Any) -> str:
    """``ros2 param get``-style line, e.g. ``Double value is: 1.4``."""
    label = _GET_LABELS.get(type_label, f"{type_label} value is:")
    if isinstance(value, bool):
        shown = str(value)
    elif isinstance(value, list):
        shown = "[" + ", ".join(str(v) for v in value) + "]"
    else:
        shown = str(value)
    return f"{label} {shown}"


# --------------------------------------------------------------------------- verbs


def _cmd_list(client: ParameterClient, ns: argparse.Namespace) -> int:
    names = client.list_parameters(prefixes=ns.prefix or ())
    types: Dict[str, int] = client.get_types(names) if (ns.param_type or ns.yaml) and names else {}
    if ns.yaml:
        doc = {n: type_name(types[n]) for n in names}
        sys.stdout.write(yaml.safe_dump(doc, default_flow_style=False, sort_keys=False) if doc else "{}\n")
        return EXIT_OK
    for name in names:
        print(f"  {name} (type: {type_name(types[name])})" if ns.param_type else f"  {name}")
    return EXIT_OK


def _cmd_get(client: ParameterClient, ns: argparse.Namespace) -> int:
    pvalue = client.get_value(ns.name)
    value = value_to_python(pvalue)
    if ns.yaml:
        print(format_yaml_value(value))
    elif ns.hide_type:
        print(value)
    else:
        print(format_get(type_name(pvalue.type), value))
    return EXIT_OK


def _report_sets(outcomes: Sequence[SetOutcome], declared: Dict[str, int], node: str, multi: bool) -> int:
    code = EXIT_OK
    for out in outcomes:
        prefix = f"{out.name}: " if multi else ""
        if out.successful:
            msg = "Set parameter successful" + (f": {out.reason}" if out.reason else "")
            print(prefix + msg)
            continue
        reason = out.reason or "(no reason given)"
        if out.name not in declared:
            print(
                f"{prefix}Setting parameter failed: parameter '{out.name}' not declared on node "
                f"'{node}': {reason}",
                file=sys.stderr,
            )
            code = max(code, EXIT_PARAM_NOT_FOUND)
        else:
            print(f"{prefix}Setting parameter failed: {reason}", file=sys.stderr)
            code = EXIT_REJECTED
    return code


def _report_atomic_failure(outcomes: Sequence[SetOutcome], declared: Dict[str, int]) -> int:
    failed = [o for o in outcomes if not o.successful and not o.skipped]
    reason = failed[0].reason or "(no reason given)"
    names = ", ".join(o.name for o in failed)
    print(f"Setting parameters atomically failed, nothing changed ({names}): {reason}", file=sys.stderr)
    undeclared = [o.name for o in failed if o.name not in declared]
    return EXIT_PARAM_NOT_FOUND if undeclared and len(undeclared) == len(failed) else EXIT_REJECTED


def _cmd_set(client: ParameterClient, ns: argparse.Namespace) -> int:
    items = [ns.name, ns.value, *ns.more]
    if len(items) % 2:
        print("error: parameters must be given as NAME VALUE pairs", file=sys.stderr)
        return EXIT_ERROR
    pairs: Dict[str, str] = {}
    for name, value in zip(items[::2], items[1::2]):
        pairs[name] = value
    outcomes, declared = client.set_from_text(pairs, atomic=ns.atomic)
    if ns.atomic and not all(o.successful for o in outcomes):
        return _report_atomic_failure(outcomes, declared)
    return _report_sets(outcomes, declared, client.node_name, multi=len(pairs) > 1)


def _descriptor_dict(desc: Any) -> Dict[str, Any]:
    def ranges(items: Sequence[Any]) -> List[Dict[str, Any]]:
        return [{"from_value": r.from_value, "to_value": r.to_value, "step": r.step} for r in items]

    return {
        "type": type_name(desc.type),
        "description": desc.description,
        "read_only": bool(desc.read_only),
        "dynamic_typing": bool(desc.dynamic_typing),
        "additional_constraints": desc.additional_constraints,
        "floating_point_range": ranges(desc.floating_point_range),
        "integer_range": ranges(desc.integer_range),
    }


def _cmd_describe(client: ParameterClient, ns: argparse.Namespace) -> int:
    names = [ns.name, *ns.more]
    descs = client.describe(names)
    if ns.yaml:
        doc = {n: _descriptor_dict(descs[n]) for n in names}
        sys.stdout.write(yaml.safe_dump(doc, default_flow_style=False, sort_keys=False))
        return EXIT_OK
    for name in names:
        desc = descs[name]
        print(f"Parameter name: {name}")
        print(f"  Type: {type_name(desc.type)}")
        if desc.description:
            print(f"  Description: {desc.description}")
        print("  Constraints:")
        if desc.read_only:
            print("    Read only: true")
        if desc.dynamic_typing:
            print("    Dynamic typing: true")
        rng = list(desc.floating_point_range) + list(desc.integer_range)
        if rng:
            print(f"    Min value: {rng[0].from_value}")
            print(f"    Max value: {rng[0].to_value}")
            if rng[0].step:
                print(f"    Step: {rng[0].step}")
        if desc.additional_constraints:
            print(f"    Additional constraints: {desc.additional_constraints}")
    return EXIT_OK


def _cmd_dump(client: ParameterClient, ns: argparse.Namespace) -> int:
    text = yaml.safe_dump(client.dump(), default_flow_style=False, sort_keys=False)
    if ns.output:
        try:
            with open(ns.output, "w", encoding="utf-8") as fh:
                fh.write(text)
        except OSError as exc:
            raise ParamClientError(f"cannot write '{ns.output}': {exc}") from exc
    else:
        sys.stdout.write(text)
    return EXIT_OK


def _cmd_load(client: ParameterClient, ns: argparse.Namespace) -> int:
    flat = read_parameter_file(ns.file, client.node_name, use_wildcard=not ns.no_wildcard)
    if not flat:
        print(f"no parameters for '{client.node_name}' in '{ns.file}'", file=sys.stderr)
        return EXIT_OK
    outcomes = client.load(flat, atomic=ns.atomic)
    if ns.atomic and any(not o.successful for o in outcomes):
        unconvertible = [o for o in outcomes if o.reason.startswith("cannot convert")]
        for out in unconvertible:
            print(f"Set parameter {out.name} failed: {out.reason}", file=sys.stderr)
        if unconvertible:
            print("Nothing was sent (atomic load).", file=sys.stderr)
        else:
            _report_atomic_failure(outcomes, {o.name: 0 for o in outcomes})
        return EXIT_REJECTED
    code = EXIT_OK
    for out in outcomes:
        if out.skipped:
            print(f"Skipped parameter {out.name}: {out.reason}")
        elif out.successful:
            print(f"Set parameter {out.name} successful")
        else:
            print(f"Set parameter {out.name} failed: {out.reason or '(no reason given)'}", file=sys.stderr)
            code = EXIT_REJECTED
    return code


# --------------------------------------------------------------------------- parser


def build_parser() -> argparse.ArgumentParser:
    """The ``lff-param`` argument parser (without the ``--ros-args`` part)."""
    common = _Parser(add_help=False)
    common.add_argument(
        "--timeout",
        type=_positive_float,
        default=argparse.SUPPRESS,
        metavar="S",
        help=f"bound for each service wait and call in seconds (default {DEFAULT_TIMEOUT:g})",
    )
    parser = _Parser(
        prog="lff-param",
        parents=[common],
        description="Inspect and change parameters of a running ROS 2 node "
        "(like 'ros2 param'). Append '--ros-args ...' for rclpy arguments.",
        epilog="exit codes: 0 ok, 1 error, 2 node not found, 3 unknown parameter, "
        "4 rejected by the node, 5 service timeout",
    )
    sub = parser.add_subparsers(dest="verb", metavar="VERB", required=True, parser_class=_Parser)

    def verb(name: str, helptext: str, func: Callable[[ParameterClient, argparse.Namespace], int]) -> argparse.ArgumentParser:
        p = sub.add_parser(name, parents=[common], help=helptext, description=helptext)
        p.add_argument("node", metavar="NODE", help="node name, absolute (/lff/x) or relative (x)")
        p.set_defaults(func=func)
        return p

    p = verb("list", "list the node's parameter names", _cmd_list)
    p.add_argument("--prefix", action="append", metavar="P", help="only names under this prefix")
    p.add_argument("--param-type", action="store_true", help="show each parameter's type")
    p.add_argument("--yaml", action="store_true", help="print 'name: type' YAML")

    p = verb("get", "print a parameter's value", _cmd_get)
    p.add_argument("name", metavar="NAME")
    p.add_argument("--hide-type", action="store_true", help="print only the value")
    p.add_argument("--yaml", action="store_true", help="print the value as one-line YAML")

    p = verb("set", "set parameters (VALUE is YAML: 1, 1.5, true, [1, 2], text)", _cmd_set)
    p.add_argument("name", metavar="NAME")
    p.add_argument("value", metavar="VALUE")
    p.add_argument("more", nargs="*", metavar="NAME VALUE", help="further pairs")
    p.add_argument("--atomic", action="store_true", help="all or nothing (set_parameters_atomically)")

    p = verb("describe", "show type, description and constraints", _cmd_describe)
    p.add_argument("name", metavar="NAME")
    p.add_argument("more", nargs="*", metavar="NAME")
    p.add_argument("--yaml", action="store_true", help="print the descriptors as YAML")

    p = verb("dump", "print all parameters as a ros__parameters YAML file", _cmd_dump)
    p.add_argument("--output", "-o", metavar="FILE", help="write to FILE instead of stdout")

    p = verb("load", "set parameters from a ros__parameters YAML file", _cmd_load)
    p.add_argument("file", metavar="FILE")
    p.add_argument("--atomic", action="store_true", help="all or nothing (set_parameters_atomically)")
    p.add_argument("--no-wildcard", action="store_true", help="ignore wildcard keys such as '/**'")
    return parser


def main(args: Optional[Sequence[str]] = None) -> int:
    """Run ``lff-param``; returns the exit code."""
    argv = list(sys.argv[1:] if args is None else args)
    user_args, ros_args = split_ros_args(argv)
    parser = build_parser()
    try:
        ns = parser.parse_args(user_args)
    except _UsageError:
        return EXIT_ERROR
    except SystemExit as exc:  # --help
        return exc.code if isinstance(exc.code, int) else EXIT_ERROR
    timeout: float = getattr(ns, "timeout", DEFAULT_TIMEOUT)
    session = ParamSession(ros_args, timeout=timeout)
    try:
        try:
            session.open()
        except Exception as exc:  # noqa: BLE001 - rclpy raises several types here
            print(f"error: cannot initialise ROS ({type(exc).__name__}): {exc}", file=sys.stderr)
            return EXIT_ERROR
        client = session.client(ns.node)
        return int(ns.func(client, ns))
    except NodeNotFoundError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_NODE_NOT_FOUND
    except ParameterNotFoundError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_PARAM_NOT_FOUND
    except ServiceTimeoutError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_TIMEOUT
    except ParamClientError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED
    finally:
        session.close()


if __name__ == "__main__":
    sys.exit(main())
