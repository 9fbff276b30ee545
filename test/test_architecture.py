"""The import rules of docs/architecture.md, checked on the source text (``ast``, nothing is imported).

Every ``*.py`` under src/ is found by walking the tree (no module list: a module split into several, or a
new one, is checked as soon as it exists) and parsed; every import is collected wherever it stands (module
level, inside functions, under ``if TYPE_CHECKING``), relative imports resolved to absolute names, plus
``importlib.import_module("...")`` / ``__import__("...")`` with a literal name. The rules are at package /
sub-package granularity:

1. ``lff_common`` imports no lff package but ``lff_interfaces``.
2. ``lff_master``, ``lff_slave``, ``lff_channel`` import only ``lff_common``, ``lff_interfaces`` and
   themselves.
3. No package but ``lff_bringup`` imports ``lff_bringup`` (it is the top of the stack).
4. The ROS-free modules (:data:`ROS_FREE`; a package entry covers everything under it) import no ROS
   package (:func:`is_ros`) and only lff modules that are ROS-free themselves, transitively (the parent
   packages a module import runs included).
5. Nothing that ``lff_bringup.offline`` or the tuning cores (:data:`OFFLINE_LIKE`) import, directly or
   transitively, is under ``lff_bringup.{bringup, bag, params, net, console}``.
6. ``lff_bringup.bringup`` imports, of ``lff_bringup``, only ``config``, ``offline``, ``bag`` and itself.
7. Nothing outside ``lff_bringup.net`` imports ``lff_bringup.net``.

Each checker takes the module table of any source root: the synthetic trees at the end prove that each
rule reports a violation.
"""

from __future__ import annotations

import ast
from collections import deque
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src"

# ------------------------------------------------------------------------------------------- the rules
NODE_PACKAGES = ("lff_master", "lff_slave", "lff_channel")
INTERFACES = "lff_interfaces"  # rosidl messages: generated at set-up, not Python under src/, and ROS

# Modules that must import without ROS (docs/architecture.md, "ROS-free and ROS-facing"). An entry covers
# the module and, when it is a package, every module under it.
ROS_FREE = (
    "lff_common.jit",
    "lff_common.paramspec",
    "lff_common.tick_clock",
    "lff_common.tdpn",
    "lff_common.safety",
    "lff_common.driver_msgs",
    "lff_common.realtime",
    "lff_master.core",
    "lff_master.params",
    "lff_slave.core",
    "lff_slave.params",
    "lff_channel.delay_line",
    "lff_channel.params",
    "lff_bringup.config",
    "lff_bringup.offline",
    "lff_bringup.tuning.identify",
    "lff_bringup.tuning.tune",
    "lff_bringup.tuning.plots",
)

OFFLINE = "lff_bringup.offline"
# ROS-free modules that, like the offline simulation, must not depend on bringup, bag, params, net or console
OFFLINE_LIKE = (OFFLINE, "lff_bringup.tuning.identify", "lff_bringup.tuning.tune", "lff_bringup.tuning.plots")
OFFLINE_FORBIDDEN = ("lff_bringup.bringup", "lff_bringup.bag", "lff_bringup.params", "lff_bringup.net",
                     "lff_bringup.console")
BRINGUP = "lff_bringup.bringup"
BRINGUP_MAY_IMPORT = ("lff_bringup.config", "lff_bringup.offline", "lff_bringup.bag", "lff_bringup.bringup")
NET = "lff_bringup.net"

# ROS Python packages: client library, middleware, rosidl, ament/launch tooling and every message package.
# (``rosbags`` is a pure-Python bag library, not ROS, and is allowed.)
ROS_NAMES = frozenset({
    "rclpy", "rpyutils", "tracetools", "domain_coordinator", "message_filters", "ros2cli", "ros2run",
    "ros2launch", "launch", "launch_ros", "launch_testing", "launch_testing_ros", "ament_index_python",
    "ament_package", "catkin_pkg", "osrf_pycommon", "rosbag2_py", INTERFACES,
})
ROS_PREFIXES = ("rcl", "rmw", "rcutils", "rcpputils", "rosidl", "rosbag2", "ros2", "ament_", "tf2", "launch_")
ROS_SUFFIXES = ("_msgs", "_srvs", "_actions", "_interfaces")


def is_ros(name: str) -> bool:
    """Whether the absolute module ``name`` belongs to a ROS Python package."""
    top = name.split(".")[0]
    return top in ROS_NAMES or top.startswith(ROS_PREFIXES) or top.endswith(ROS_SUFFIXES)


def is_lff(name: str) -> bool:
    return name.split(".")[0].startswith("lff_")


def under(name: str, prefix: str) -> bool:
    """``name`` is ``prefix`` or a module below it."""
    return name == prefix or name.startswith(prefix + ".")


def top(name: str) -> str:
    return name.split(".")[0]


# ------------------------------------------------------------------------------------------- the walker
@dataclass(frozen=True)
class Import:
    name: str  # absolute module name (for ``from X import y``: X.y when that is a module of the tree)
    line: int


@dataclass
class Module:
    name: str
    path: Path
    is_package: bool
    imports: list[Import] = field(default_factory=list)

    @property
    def package(self) -> str:
        return self.name if self.is_package else self.name.rpartition(".")[0]

    def where(self, line: int) -> str:
        return f"{self.path}:{line}"


class ImportResolutionError(ValueError):
    pass


def _module_name(root: Path, path: Path) -> tuple[str, bool]:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        return ".".join(parts[:-1]), True
    return ".".join(parts), False


def _resolve_relative(mod: Module, level: int, target: str | None, line: int) -> str:
    base = mod.package.split(".") if mod.package else []
    if level - 1 > len(base) - 1:
        raise ImportResolutionError(f"{mod.where(line)}: relative import beyond the top-level package")
    base = base[: len(base) - (level - 1)]
    return ".".join(base + ([target] if target else []))


def _literal_dynamic_import(node: ast.Call) -> str | None:
    """``importlib.import_module("a.b")``, ``import_module("a.b")`` or ``__import__("a.b")``."""
    func = node.func
    name = func.attr if isinstance(func, ast.Attribute) else func.id if isinstance(func, ast.Name) else None
    if name not in ("import_module", "__import__") or not node.args:
        return None
    arg = node.args[0]
    if isinstance(arg, ast.Constant) and isinstance(arg.value, str) and not arg.value.startswith("."):
        return arg.value
    return None


def _raw_imports(mod: Module, tree: ast.AST) -> Iterable[tuple[str, list[str], int]]:
    """(module, names imported from it or [], line) for every import statement anywhere in the module."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, [], node.lineno
        elif isinstance(node, ast.ImportFrom):
            base = _resolve_relative(mod, node.level, node.module, node.lineno) if node.level else node.module
            yield base or "", [a.name for a in node.names if a.name != "*"], node.lineno
        elif isinstance(node, ast.Call):
            name = _literal_dynamic_import(node)
            if name:
                yield name, [], node.lineno


def discover(root: Path) -> dict[str, Module]:
    """Every module under ``root`` (a source root such as src/), parsed, with its resolved imports."""
    modules: dict[str, Module] = {}
    trees: dict[str, ast.AST] = {}
    for path in sorted(root.rglob("*.py")):
        rel = path.relative_to(root)
        if any(p == "__pycache__" or p.startswith(".") for p in rel.parts):
            continue
        name, is_pkg = _module_name(root, path)
        if not name:
            continue
        try:
            trees[name] = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        except SyntaxError as exc:
            raise AssertionError(f"{path}:{exc.lineno}: cannot parse: {exc.msg}") from exc
        modules[name] = Module(name, path, is_pkg)
    for name, mod in modules.items():
        for base, names, line in _raw_imports(mod, trees[name]):
            subs = [f"{base}.{n}" for n in names if f"{base}.{n}" in modules]
            # ``from pkg import sub`` imports the module pkg.sub; ``from mod import obj`` imports mod
            if subs:
                mod.imports += [Import(s, line) for s in subs]
            if len(subs) < len(names) or not names:
                mod.imports.append(Import(base, line))
    return modules


def known(modules: Mapping[str, Module], name: str) -> str | None:
    """The longest prefix of ``name`` that is a module of the tree (``a.b.C`` -> ``a.b``), or None."""
    parts = name.split(".")
    for n in range(len(parts), 0, -1):
        candidate = ".".join(parts[:n])
        if candidate in modules:
            return candidate
    return None


def parents(name: str) -> list[str]:
    parts = name.split(".")
    return [".".join(parts[:n]) for n in range(1, len(parts))]


def dependencies(modules: Mapping[str, Module], name: str) -> dict[str, list[str]]:
    """Every module of the tree that importing ``name`` runs (its parent packages, what it imports, their
    parent packages, ... transitively), each with the shortest chain of modules from ``name`` to it."""
    chains = {name: [name]}
    queue = deque([name])
    for p in parents(name):
        if p in modules and p not in chains:
            chains[p] = [name, p]
            queue.append(p)
    while queue:
        current = queue.popleft()
        for imp in modules[current].imports:
            target = known(modules, imp.name)
            if target is None:
                continue
            for dep in [p for p in parents(target) if p in modules] + [target]:
                if dep not in chains:
                    chains[dep] = chains[current] + [dep]
                    queue.append(dep)
    return chains


def _edges_reached(modules: Mapping[str, Module], roots: Iterable[str], bad: Callable[[Import], bool],
                   verdict: str, skip: Callable[[str], bool] = lambda name: False) -> list[str]:
    """Each import that satisfies ``bad``, made by a module one of ``roots`` runs (transitively): one line
    per offending import, ``file:line: dep imports X; ROOT <verdict> via CHAIN``, with the root of the shortest
    chain and how many other roots reach it."""
    reached: dict[tuple[str, int, str], list[tuple[int, str, list[str]]]] = {}
    for root in roots:
        for dep, chain in dependencies(modules, root).items():
            if skip(dep):
                continue
            for imp in modules[dep].imports:
                if bad(imp):
                    reached.setdefault((dep, imp.line, imp.name), []).append((len(chain), root, chain))
    out = []
    for (dep, line, name), hits in sorted(reached.items()):
        _, root, chain = min(hits)
        via = "" if len(chain) == 1 else f" via {' -> '.join(chain)}"
        more = f" (and {len(hits) - 1} more)" if len(hits) > 1 else ""
        out.append(f"{modules[dep].where(line)}: {dep} imports {name}; {root} {verdict}{via}{more}")
    return out


# ------------------------------------------------------------------------------------------- checkers
def _only_imports(modules: Mapping[str, Module], package: str, allowed: tuple[str, ...], rule: str) -> list[str]:
    out = []
    for mod in modules.values():
        if not under(mod.name, package):
            continue
        for imp in mod.imports:
            if is_lff(imp.name) and not any(under(imp.name, a) for a in allowed):
                out.append(f"{mod.where(imp.line)}: {mod.name} imports {imp.name} ({rule})")
    return out


def check_common(modules: Mapping[str, Module]) -> list[str]:
    return _only_imports(modules, "lff_common", ("lff_common", INTERFACES),
                         "lff_common imports no lff package but lff_interfaces")


def check_node_packages(modules: Mapping[str, Module]) -> list[str]:
    out = []
    for pkg in NODE_PACKAGES:
        out += _only_imports(modules, pkg, (pkg, "lff_common", INTERFACES),
                             f"{pkg} imports only lff_common, lff_interfaces and itself")
    return out


def check_bringup_on_top(modules: Mapping[str, Module]) -> list[str]:
    out = []
    for mod in modules.values():
        if under(mod.name, "lff_bringup"):
            continue
        for imp in mod.imports:
            if under(imp.name, "lff_bringup"):
                out.append(f"{mod.where(imp.line)}: {mod.name} imports {imp.name} (only lff_bringup imports lff_bringup)")
    return out


def ros_free_modules(modules: Mapping[str, Module]) -> list[str]:
    return sorted(m for m in modules if any(under(m, p) for p in ROS_FREE))


def check_ros_free(modules: Mapping[str, Module]) -> list[str]:
    return _edges_reached(modules, ros_free_modules(modules), lambda imp: is_ros(imp.name), "must be ROS-free")


def check_offline(modules: Mapping[str, Module]) -> list[str]:
    """Each import edge, from a module the offline simulation runs, into a forbidden sub-package."""
    def forbidden(name: str) -> bool:
        return any(under(name, f) for f in OFFLINE_FORBIDDEN)

    roots = sorted(m for m in modules if any(under(m, r) for r in OFFLINE_LIKE))
    return _edges_reached(modules, roots, lambda imp: forbidden(known(modules, imp.name) or imp.name),
                          f"must not depend on {', '.join(OFFLINE_FORBIDDEN)}",
                          skip=forbidden)  # inside a forbidden module: reported at the edge into it


def check_bringup_subpackage(modules: Mapping[str, Module]) -> list[str]:
    out = []
    for mod in modules.values():
        if not under(mod.name, BRINGUP):
            continue
        for imp in mod.imports:
            # the bare package (``from lff_bringup import config``) resolves to lff_bringup.config; the
            # package lff_bringup itself (its __init__) is allowed
            if under(imp.name, "lff_bringup") and imp.name != "lff_bringup" and not any(
                under(imp.name, a) for a in BRINGUP_MAY_IMPORT
            ):
                out.append(f"{mod.where(imp.line)}: {mod.name} imports {imp.name} "
                           f"({BRINGUP} imports of lff_bringup only {', '.join(BRINGUP_MAY_IMPORT)})")
    return out


def check_net_private(modules: Mapping[str, Module]) -> list[str]:
    out = []
    for mod in modules.values():
        if under(mod.name, NET):
            continue
        for imp in mod.imports:
            if under(imp.name, NET):
                out.append(f"{mod.where(imp.line)}: {mod.name} imports {imp.name} (nothing in src/ imports {NET})")
    return out


CHECKS = {
    "common": check_common,
    "node_packages": check_node_packages,
    "bringup_on_top": check_bringup_on_top,
    "ros_free": check_ros_free,
    "offline": check_offline,
    "bringup_subpackage": check_bringup_subpackage,
    "net_private": check_net_private,
}


# ------------------------------------------------------------------------------------------- the tree
@pytest.fixture(scope="module")
def tree() -> dict[str, Module]:
    return discover(SRC)


def test_walk_finds_every_package(tree: dict[str, Module]) -> None:
    """The walk sees the whole tree (guards against a wrong root making every rule vacuous)."""
    files = {str(p.relative_to(SRC)) for p in SRC.rglob("*.py") if "__pycache__" not in p.parts}
    assert {str(m.path.relative_to(SRC)) for m in tree.values()} == files
    for pkg in ("lff_common", "lff_bringup", *NODE_PACKAGES):
        assert pkg in tree and tree[pkg].is_package
    assert sum(len(m.imports) for m in tree.values()) > 100


def test_every_ros_free_entry_exists(tree: dict[str, Module]) -> None:
    """A renamed or moved ROS-free module must be renamed here too, not silently dropped from the rule."""
    missing = [p for p in ROS_FREE if p not in tree]
    assert not missing, f"ROS_FREE entries with no module under src/: {missing}"


@pytest.mark.parametrize("rule", list(CHECKS))
def test_tree_follows_rule(tree: dict[str, Module], rule: str) -> None:
    violations = CHECKS[rule](tree)
    assert not violations, f"{len(violations)} violation(s) of rule {rule}:\n" + "\n".join(violations)


# ------------------------------------------------------------------------------------------- the checker
def _write(root: Path, files: Mapping[str, str]) -> Path:
    for rel, text in files.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
    return root


# A minimal tree that follows every rule, with the same shapes as src/ (relative imports, imports inside
# functions, a ROS-facing module next to ROS-free ones).
CLEAN = {
    "lff_common/__init__.py": '"""shared"""\n',
    "lff_common/jit.py": "import numpy\n",
    "lff_common/tdpn.py": "from .jit import kernel\n",
    "lff_common/safety.py": "import math\n",
    "lff_common/paramspec.py": "",
    "lff_common/tick_clock.py": "",
    "lff_common/driver_msgs.py": "import struct\n",
    "lff_common/qos.py": "from rclpy.qos import QoSProfile\n",
    "lff_common/msg_convert.py": "def f():\n    from lff_interfaces.msg import PortEnergy\n",
    "lff_master/__init__.py": "",
    "lff_master/core/__init__.py": "from .controller import step\n",
    "lff_master/core/controller.py": "from lff_common.tdpn import energy\nfrom ..params import X\n",
    "lff_master/params.py": "from lff_common.paramspec import ParamSpec\n",
    "lff_master/master_controller_node.py": "import rclpy\nfrom lff_common import qos\nfrom .core import step\n",
    "lff_slave/__init__.py": "",
    "lff_slave/core.py": "from lff_common.jit import kernel\n",
    "lff_slave/params.py": "",
    "lff_channel/__init__.py": "",
    "lff_channel/delay_line.py": "",
    "lff_channel/params.py": "from .delay_line import DelayModel\n",
    "lff_channel/channel_node.py": "import rclpy\n",
    "lff_bringup/__init__.py": "",
    "lff_bringup/config.py": "from lff_master.params import P\nfrom lff_channel.params import C\n",
    "lff_bringup/offline/__init__.py": "",
    "lff_bringup/offline/lockstep.py": "from lff_master.core.controller import step\nfrom ..config import G\n"
                                       "def f():\n    from . import metrics\n",
    "lff_bringup/offline/metrics.py": "import numpy\n",
    "lff_bringup/bag/__init__.py": "",
    "lff_bringup/bag/recorder_node.py": "import rclpy\nfrom ..params.client import c\n",
    "lff_bringup/params/__init__.py": "",
    "lff_bringup/params/client.py": "import rcl_interfaces.msg\n",
    "lff_bringup/bringup/__init__.py": "",
    "lff_bringup/bringup/cli.py": "from lff_bringup import config\nfrom ..offline import lockstep\n"
                                  "from lff_bringup.bag import recorder_node\nfrom lff_channel.channel_node import x\n",
    "lff_bringup/net/__init__.py": "",
    "lff_bringup/net/netns.py": "import subprocess\n",
}

# (rule, file changed or added, its text, what the report must say)
VIOLATIONS = [
    ("common", "lff_common/safety.py", "from lff_master.core import controller\n", "lff_common.safety imports lff_master.core.controller"),
    ("common", "lff_common/qos.py", "def f():\n    from lff_bringup.config import G\n", "lff_common.qos imports lff_bringup.config"),
    ("node_packages", "lff_master/core/controller.py", "from lff_slave.core import k\n", "imports lff_slave.core"),
    ("node_packages", "lff_slave/core.py", "import lff_channel.delay_line\n", "lff_slave.core imports lff_channel.delay_line"),
    ("node_packages", "lff_channel/channel_node.py", "def main():\n    from lff_bringup.bringup import cli\n", "lff_channel.channel_node imports lff_bringup.bringup.cli"),
    ("node_packages", "lff_slave/params.py", "import importlib\nimportlib.import_module('lff_master.params')\n", "lff_slave.params imports lff_master.params"),
    ("bringup_on_top", "lff_master/params.py", "from lff_bringup import config\n", "lff_master.params imports lff_bringup.config"),
    ("ros_free", "lff_common/tdpn.py", "def f():\n    import rclpy.node\n", "lff_common.tdpn imports rclpy.node"),
    ("ros_free", "lff_slave/params.py", "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from geometry_msgs.msg import Twist\n", "imports geometry_msgs.msg"),
    ("ros_free", "lff_master/core/controller.py", "from lff_interfaces.msg import MasterState\n", "lff_master.core.controller imports lff_interfaces.msg"),
    # transitive: a ROS-free module imports a ROS-facing lff module
    ("ros_free", "lff_channel/params.py", "from lff_common.qos import Q\n", "lff_common.qos imports rclpy.qos; lff_channel.params must be ROS-free via lff_channel.params -> lff_common.qos"),
    # transitive through a relative import inside a function and the package __init__ that runs first
    ("ros_free", "lff_master/core/__init__.py", "def f():\n    from .. import master_controller_node\n", "lff_master.master_controller_node imports rclpy"),
    ("ros_free", "lff_bringup/offline/metrics.py", "from ..bag import recorder_node\n", "lff_bringup.bag.recorder_node imports rclpy"),
    ("ros_free", "lff_bringup/config.py", "import rosidl_runtime_py\n", "lff_bringup.config imports rosidl_runtime_py"),
    ("offline", "lff_bringup/offline/metrics.py", "from lff_bringup.net.netns import ns\n", "lff_bringup.offline.metrics imports lff_bringup.net.netns; lff_bringup.offline.metrics must not depend"),
    ("offline", "lff_bringup/config.py", "from lff_bringup.bag import recorder_node\n", "lff_bringup.config imports lff_bringup.bag.recorder_node; lff_bringup.offline.lockstep must not depend"),
    ("bringup_subpackage", "lff_bringup/bringup/cli.py", "from ..params.client import c\n", "lff_bringup.bringup.cli imports lff_bringup.params.client"),
    ("net_private", "lff_bringup/bag/recorder_node.py", "def f():\n    from lff_bringup.net import netns\n", "lff_bringup.bag.recorder_node imports lff_bringup.net.netns"),
]


def test_clean_synthetic_tree_passes(tmp_path: Path) -> None:
    modules = discover(_write(tmp_path, CLEAN))
    for rule, check in CHECKS.items():
        assert check(modules) == [], rule


@pytest.mark.parametrize(("rule", "rel", "text", "expected"), VIOLATIONS,
                         ids=[f"{v[0]}:{v[1]}" for v in VIOLATIONS])
def test_checker_reports_violation(tmp_path: Path, rule: str, rel: str, text: str, expected: str) -> None:
    modules = discover(_write(tmp_path, {**CLEAN, rel: text}))
    violations = CHECKS[rule](modules)
    assert any(expected in v for v in violations), violations
    # the report points at the offending file and line
    assert all(":" in v.split(" ")[0] for v in violations)
    assert any(str(tmp_path) in v for v in violations)


def test_every_rule_has_a_failing_case() -> None:
    assert {v[0] for v in VIOLATIONS} == set(CHECKS)


def test_resolution(tmp_path: Path) -> None:
    """Relative imports (any level, from a package or a module), ``from pkg import submodule``, imports in
    functions and literal dynamic imports come out as absolute module names with their lines."""
    modules = discover(_write(tmp_path, {
        "a/__init__.py": "from . import b\nfrom .b import thing\n",
        "a/b.py": "",
        "a/c/__init__.py": "",
        "a/c/d.py": "from ..b import x\nfrom . import e, not_a_module\nfrom .. import b\n"
                    "def f():\n    import os.path\n    __import__('json')\n",
        "a/c/e.py": "",
    }))
    assert [(i.name, i.line) for i in modules["a"].imports] == [("a.b", 1), ("a.b", 2)]
    got = {(i.name, i.line) for i in modules["a.c.d"].imports}
    assert got == {("a.b", 1), ("a.c.e", 2), ("a.c", 2), ("a.b", 3), ("os.path", 5), ("json", 6)}
    assert set(dependencies(modules, "a.c.e")) == {"a", "a.b", "a.c", "a.c.e"}


def test_relative_import_beyond_top_is_an_error(tmp_path: Path) -> None:
    with pytest.raises(ImportResolutionError):
        discover(_write(tmp_path, {"a/__init__.py": "", "a/b.py": "from ... import x\n"}))


def test_is_ros() -> None:
    for name in ("rclpy", "rclpy.node", "rcl_interfaces.msg", "std_msgs.msg", "std_srvs.srv", "geometry_msgs",
                 "builtin_interfaces.msg", "lff_interfaces.msg", "rosidl_runtime_py.convert", "rosbag2_py",
                 "sensor_msgs.msg", "rpyutils", "ament_index_python.packages", "launch_ros.actions"):
        assert is_ros(name), name
    for name in ("numpy", "numba", "yaml", "rosbags.typesys", "mcap", "matplotlib.pyplot", "lff_common.jit",
                 "importlib", "json"):
        assert not is_ros(name), name
