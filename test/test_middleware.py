"""lff's middleware default (:func:`lff_common.qos.configure_middleware`): Fast DDS publishes synchronously
in every lff process, unless the user chose a mode; and every place in ``src/`` that initialises rclpy
applies it first (checked on the source with ``ast``: a new entry point that forgets it fails here)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from lff_common.qos import PUBLICATION_MODE_VAR, configure_middleware

SRC = Path(__file__).resolve().parents[1] / "src"


def test_publication_mode_defaults_to_synchronous() -> None:
    env: dict[str, str] = {}
    assert configure_middleware(env) == "SYNCHRONOUS"
    assert env == {PUBLICATION_MODE_VAR: "SYNCHRONOUS"}


@pytest.mark.parametrize("mode", ["ASYNCHRONOUS", "AUTO", "SYNCHRONOUS"])
def test_a_publication_mode_the_user_set_is_kept(mode: str) -> None:
    env = {PUBLICATION_MODE_VAR: mode, "ROS_DOMAIN_ID": "7"}
    assert configure_middleware(env) == mode
    assert env == {PUBLICATION_MODE_VAR: mode, "ROS_DOMAIN_ID": "7"}


def _is_call(node: ast.AST, dotted: str) -> bool:
    if not isinstance(node, ast.Call):
        return False
    f, parts = node.func, dotted.split(".")
    if len(parts) == 2:
        return isinstance(f, ast.Attribute) and f.attr == parts[1] and isinstance(f.value, ast.Name) \
            and f.value.id == parts[0]
    return isinstance(f, ast.Name) and f.id == dotted


def _unconfigured_inits(tree: ast.AST) -> list[int]:
    """Lines of ``rclpy.init(...)`` calls with no ``configure_middleware()`` call before them in the same
    function (or module body)."""
    bad: list[int] = []
    scopes = [tree, *(n for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)))]
    for scope in scopes:
        calls = [n for n in ast.walk(scope) if isinstance(n, ast.Call)]
        configured = [c.lineno for c in calls if _is_call(c, "configure_middleware")]
        for c in calls:
            if _is_call(c, "rclpy.init") and not any(line < c.lineno for line in configured):
                bad.append(c.lineno)
    return sorted(set(bad))


def test_every_rclpy_init_in_src_configures_the_middleware_first() -> None:
    inits, missing = 0, []
    for path in sorted(SRC.rglob("*.py")):
        if "node_modules" in path.parts:
            continue
        text = path.read_text()
        if "rclpy.init(" not in text:
            continue
        tree = ast.parse(text, filename=str(path))
        inits += sum(1 for n in ast.walk(tree) if _is_call(n, "rclpy.init"))
        missing += [f"{path.relative_to(SRC)}:{line}" for line in _unconfigured_inits(tree)]
    assert inits >= 8, inits  # the node mains, channel, recorder, bringup's graph/isolate/check, console, lff-param
    assert missing == [], missing


def test_the_source_check_reports_a_missing_call() -> None:
    """The checker itself: an init without the call, or with the call after it, is reported."""
    good = ast.parse("def main():\n    configure_middleware()\n    rclpy.init(args=None)\n")
    late = ast.parse("def main():\n    rclpy.init(args=None)\n    configure_middleware()\n")
    none = ast.parse("import rclpy\nrclpy.init()\n")
    assert _unconfigured_inits(good) == []
    assert _unconfigured_inits(late) == [2]
    assert _unconfigured_inits(none) == [2]
