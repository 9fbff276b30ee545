"""The validated plan of a run: ``lff-bringup``'s command line, its checks (everything is validated
before any node exists), the exit codes and the errors the run stages raise."""

from __future__ import annotations

import argparse
import math
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..config import (
    DEFAULT_CONFIG,
    ConfigError,
    apply_sets,
    load_config_file,
    resolve_graph,
)
from . import graph as G

__all__ = ["EXIT_OK", "EXIT_NODE_FAILED", "EXIT_CONFIG", "EXIT_STARTUP", "STOP_STAGES", "StartupError",
           "RunIncomplete", "log", "parse_args", "Plan", "prepare"]



EXIT_OK, EXIT_NODE_FAILED, EXIT_CONFIG, EXIT_STARTUP = 0, 1, 2, 3
DEFAULT_SUMMARY = Path("results/bringup/summary.json")
# isolate: after a node death, the longest wait for the master's fallback (slave data silent 100 ms +
# fade 50 ms after the last data, plus bringup's 50 ms poll and margin for a loaded machine)
FAULT_GRACE_S = 0.5
# isolate: stop order, one stage after the other (supervisor.stop_all): the master controller first (it
# ramps its command to zero on the way out while the device still applies it), the recorder last
STOP_STAGES = (("master_controller",), ("master_device_sim", "channel", "slave"), (G.RECORDER.name,))


class StartupError(RuntimeError):
    """Start-up check failed (exit 3)."""


class RunIncomplete(RuntimeError):
    """The run did not reach its end (exit 1)."""


def log(msg: str) -> None:
    print(f"[lff-bringup] {msg}", file=sys.stderr, flush=True)


# ------------------------------------------------------------------------------------------- CLI
def parse_args(argv: Sequence[str] | None) -> tuple[argparse.Namespace, list[str]]:
    argv = list(sys.argv[1:] if argv is None else argv)
    ros_args: list[str] = []
    if "--ros-args" in argv:
        i = argv.index("--ros-args")
        argv, ros_args = argv[:i], argv[i + 1 :]
        if "--" in ros_args:  # "--ros-args ... --" ends the ROS arguments
            j = ros_args.index("--")
            argv += ros_args[j + 1 :]
            ros_args = ros_args[:j]
    p = argparse.ArgumentParser(
        prog="lff-bringup",
        description="Start the lff teleoperation graph (sim or hardware) from one YAML, without ros2 launch.",
        epilog="Everything after --ros-args is passed to every node (e.g. -r /old:=/new remappings).",
    )
    p.add_argument("--config", type=Path, default=None, help=f"graph YAML in ros__parameters form (default {DEFAULT_CONFIG})")
    p.add_argument("--mode", choices=("sim", "hardware"), default="sim")
    p.add_argument("--method", default=G.DEFAULT_METHOD,
                   help=f"{', '.join(G.METHODS)} or SCHEDULE/PASSIVITY (default {G.DEFAULT_METHOD}: logistic + TDPA)")
    p.add_argument("--duration", type=float, default=None, help="stop after S seconds (sim default: the whole trajectory)")
    p.add_argument("--record", type=Path, default=None, metavar="DIR", help="record a rosbag2 bag into DIR")
    p.add_argument("--recorder", choices=("tap", "process", "composed"), default="tap",
                   help="--record with --compose: tap (default): the recorder process reads the composed nodes' "
                        "published bytes from shared memory (no DDS reader on the 1 kHz topics) and records the "
                        "rest over DDS; process: the recorder process subscribes every topic over DDS; composed: "
                        "the recorder in the graph's process and thread. Other layouts always record over DDS")
    p.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID for every node (default: inherited)")
    layout = p.add_mutually_exclusive_group()
    layout.add_argument("--compose", dest="layout", action="store_const", const="compose",
                        help="all nodes in this process on one executor (default)")
    layout.add_argument("--isolate", dest="layout", action="store_const", const="isolate",
                        help="each node in its own process")
    layout.add_argument("--split", dest="layout", action="store_const", const="split",
                        help="two processes, each composing its nodes: master side | channel + slave")
    layout.add_argument("--groups", default=None, metavar="A+B,C+D",
                        help="custom processes: '+' joins nodes composed in one process, ',' separates processes")
    p.set_defaults(layout="compose")
    p.add_argument("--only", default=None, help="start only these sides: master, slave, channel (comma separated)")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="NODE.PARAM=VALUE",
                   help="override one parameter (YAML value), repeatable")
    p.add_argument("--executor", choices=("events", "single"), default="events",
                   help="executor of the node(s): EventsExecutor (default) or SingleThreadedExecutor (comparison)")
    p.add_argument("--summary", type=Path, default=None, help=f"summary.json path when not recording (default {DEFAULT_SUMMARY})")
    p.add_argument("--rt-priority", default="auto", metavar="N|auto",
                   help="SCHED_FIFO priority N (1..99) for the nodes' control threads only, set once the nodes "
                        "exist (the DDS receive and event threads one below, the other DDS threads SCHED_OTHER; needs root, "
                        "CAP_SYS_NICE or ulimit -r); 0 = normal scheduling; auto (default) = 50 where the machine "
                        "permits it and the layout has no more processes than cores, else 0")
    p.add_argument("--match-timeout", type=float, default=30.0, help="bound of the wait for all peers [s]")
    p.add_argument("--input-timeout", type=float, default=5.0, help="hardware: bound of the wait for each driver input [s]")
    p.add_argument("--no-metrics", action="store_true", help="do not collect traces (no RMSE in the summary)")
    p.add_argument("--log-dir", type=Path, default=None, help="isolate: where node logs go (default: a temp dir)")
    p.add_argument("--fault-grace-s", type=float, default=FAULT_GRACE_S, metavar="S",
                   help="isolate: when a node other than master_controller dies, keep the master controller and "
                        "the device running until the master has fallen back, at most S seconds, before stopping "
                        f"the graph (default {FAULT_GRACE_S:g})")
    p.add_argument("--quiet", action="store_true", help="no summary table on stdout")
    p.add_argument("--console", type=int, nargs="?", const=8080, default=None, metavar="PORT",
                   help="also start lff-console (the live console in the browser) on PORT (default 8080), as its "
                        "own process on localhost (docs/console.md)")
    p.add_argument("--console-foxglove", type=int, default=None, metavar="PORT",
                   help="the console also serves the Foxglove WebSocket protocol on PORT (lff-console --foxglove; "
                        "implies --console)")
    chk = p.add_argument_group("bring-up check (--mode hardware; docs/hardware.md)")
    chk.add_argument("--check", action="store_true",
                     help="before the loop closes, check the live drivers step by step (inputs, frames/stamps, F/T "
                          "bias, sign, command path, e-stop/watchdog); a failed step ends the run (exit 3)")
    chk.add_argument("--check-only", action="store_true", help="run the check and stop (implies --check)")
    chk.add_argument("--consent-test-force", action="store_true",
                     help="the operator consents to the check's test force on the device (without it the command "
                          "path step fails)")
    chk.add_argument("--test-force", type=float, default=2.0, metavar="N", help="test force along +x [N] (<= 5)")
    chk.add_argument("--input-rate", type=float, default=None, metavar="HZ",
                     help="expected driver rate (default: the consuming node's rate_hz); >= 90 %% passes")
    chk.add_argument("--check-window", type=float, default=1.0, metavar="S", help="measuring window of a step [s]")
    chk.add_argument("--settle", type=float, default=2.0, metavar="S", help="wait after 'let go' before the bias [s]")
    chk.add_argument("--bias-max", type=float, default=2.0, metavar="N", help="largest F/T bias that passes [N]")
    chk.add_argument("--push-force", type=float, default=2.0, metavar="N", help="|F_h x| that counts as the push [N]")
    chk.add_argument("--push-timeout", type=float, default=15.0, metavar="S", help="wait for the push [s]")
    chk.add_argument("--check-latency", type=float, default=0.03, metavar="S",
                     help="delivery allowance added to the e-stop and watchdog bounds [s]")
    a = p.parse_args(argv)
    if a.console is not None and not 0 <= a.console <= 65535:
        p.error(f"--console {a.console}: the port must be 0 .. 65535")
    if a.console_foxglove is not None:
        if not 0 <= a.console_foxglove <= 65535:
            p.error(f"--console-foxglove {a.console_foxglove}: the port must be 0 .. 65535")
        if a.console is None:
            a.console = 8080
    return a, ros_args


@dataclass
class Plan:
    """A validated run: everything decided before any node starts."""

    args: argparse.Namespace
    ros_args: list[str]
    values: dict[str, dict[str, Any]]         # resolved parameters of every node of the mode
    nodes: list[G.NodeSpec]                   # nodes started here
    graph_nodes: list[G.NodeSpec]             # nodes of the whole graph (local + remote)
    groups: list[list[G.NodeSpec]]            # processes (isolate/split/groups layouts)
    config_path: Path | None
    domain_id: int | None
    duration_s: float | None
    trajectory_s: float | None
    summary_path: Path
    method: tuple[str, str]
    recorder: str = ""                        # "", "class", "process" or "tap" (a process fed by the bag tap)
    rt_priority: int = 0                      # SCHED_FIFO of the control threads (0: normal), resolved by main()
    rt_reason: str = ""                       # why (auto: permitted or not)

    @property
    def sim(self) -> bool:
        return self.args.mode == "sim"


def prepare(argv: Sequence[str] | None = None) -> Plan:
    """Parse and validate; raises ConfigError (exit 2) on anything invalid."""
    a, ros_args = parse_args(argv)
    if a.config is not None:
        path: Path | None = a.config
        overrides = load_config_file(a.config)
    elif DEFAULT_CONFIG.is_file():
        path = DEFAULT_CONFIG
        overrides = load_config_file(DEFAULT_CONFIG)
    else:
        path, overrides = None, {}
    overrides = {k: dict(v) for k, v in overrides.items()}
    try:
        method = G.method_overrides(a.method)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    overrides.setdefault("master_controller", {}).update(method)
    if a.mode == "hardware":
        overrides.setdefault("slave", {})["mode"] = "hardware"
    if a.mode == "sim":
        # bringup starts the trajectory itself once every peer (and the recorder) is connected; an
        # explicit --set master_device_sim.trajectory.autostart=true still wins
        overrides.setdefault("master_device_sim", {})["trajectory.autostart"] = False
    overrides = apply_sets(overrides, a.sets)
    try:
        only = [s.strip() for s in a.only.split(",") if s.strip()] if a.only else None
        nodes = G.nodes_for(a.mode, only)
        graph_nodes = G.nodes_for(a.mode)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    if not nodes:
        raise ConfigError(f"--only {a.only}: no node of mode {a.mode} on that side")
    if a.mode == "hardware" and "master_device_sim" in {n.name for n in nodes}:  # pragma: no cover
        raise ConfigError("the device sim does not run in hardware mode")
    values = resolve_graph(overrides, nodes=[n.key for n in graph_nodes] + (["master_device_sim"] if a.mode == "sim" else []))
    if a.mode == "hardware" and values["slave"]["mode"] != "hardware":
        raise ConfigError("--mode hardware needs slave.mode: hardware")
    if a.mode == "sim" and values["slave"]["mode"] != "sim":
        raise ConfigError("--mode sim with slave.mode: hardware; pass --mode hardware")
    from lff_common.driver_msgs import DriverTypeError, check_position_dof
    from lff_slave.params import check_slave_drivers

    try:  # the driver types against n_dof and the slave's command option (what the nodes would refuse)
        check_position_dof(str(values["master_controller"]["types.device_position"]),
                           int(values["master_controller"]["n_dof"]))
        check_slave_drivers(values["slave"])
    except DriverTypeError as exc:
        raise ConfigError(str(exc)) from None
    if a.mode == "sim":
        # the device sim speaks WrenchStamped / Twist and takes a WrenchStamped command
        sim_types = {"types.ft_wrench": "WrenchStamped", "types.device_twist": "Twist",
                     "types.force_command": "WrenchStamped", "types.device_position": "none"}
        wrong = [f"master_controller.{k}={values['master_controller'][k]}" for k, t in sim_types.items()
                 if values["master_controller"].get(k, t) != t]
        if wrong:
            raise ConfigError(f"--mode sim: the device sim speaks the default types, not {', '.join(wrong)} "
                              "(driver types are for --mode hardware)")
    domain = a.domain_id
    if domain is not None and not 0 <= domain <= 232:
        raise ConfigError(f"--domain-id {domain}: must be 0..232 (0..101 on Linux for every node to start)")
    if domain is None and os.environ.get("ROS_DOMAIN_ID", "").strip():
        env_domain = os.environ["ROS_DOMAIN_ID"].strip()
        if not env_domain.isdigit() or not 0 <= int(env_domain) <= 232:
            raise ConfigError(f"ROS_DOMAIN_ID={env_domain!r} is not a domain id 0..232")
    if a.duration is not None and not (math.isfinite(a.duration) and a.duration > 0.0):
        raise ConfigError(f"--duration {a.duration}: must be > 0")
    rt = str(a.rt_priority).strip().lower()
    if rt != "auto":
        if not rt.lstrip("-").isdigit() or not 0 <= int(rt) <= 99:
            raise ConfigError(f"--rt-priority {a.rt_priority}: must be 1..99, 0 (off) or auto")
        a.rt_priority = int(rt)
    else:
        a.rt_priority = "auto"
    if a.check_only:
        a.check = True
    if a.check and a.mode != "hardware":
        raise ConfigError("--check checks the live drivers: it needs --mode hardware")
    if a.check and a.layout != "compose":
        raise ConfigError("--check runs before the graph starts in this process: use the default --compose layout")
    if not (0.0 < a.test_force <= 5.0):
        raise ConfigError(f"--test-force {a.test_force}: must be in (0, 5] N")
    for name in ("check_window", "settle", "bias_max", "push_force", "push_timeout", "check_latency"):
        value = getattr(a, name)
        if not (math.isfinite(value) and value >= 0.0) or (name in ("check_window", "push_force", "push_timeout") and value == 0.0):
            raise ConfigError(f"--{name.replace('_', '-')} {value}: must be > 0")
    if a.input_rate is not None and not (math.isfinite(a.input_rate) and a.input_rate > 0.0):
        raise ConfigError(f"--input-rate {a.input_rate}: must be > 0")
    if a.match_timeout <= 0 or a.input_timeout <= 0:
        raise ConfigError("--match-timeout and --input-timeout must be > 0")
    if not (math.isfinite(a.fault_grace_s) and 0.0 <= a.fault_grace_s <= 10.0):
        raise ConfigError(f"--fault-grace-s {a.fault_grace_s}: must be 0..10 s")
    trajectory_s = None
    if a.mode == "sim":
        from lff_master.params import trajectory_from_values

        trajectory_s = trajectory_from_values(values["master_device_sim"]).duration_s
    if a.mode == "hardware" and a.duration is None:
        duration = None  # until Ctrl-C
    elif a.duration is not None:
        duration = a.duration
    else:  # the trajectory starts trajectory.start_delay after bringup's start call
        duration = (trajectory_s or 0.0) + float(values["master_device_sim"]["trajectory.start_delay"])
    recorder = ""
    if a.record is not None:
        recorder = _recorder_kind(a.recorder if a.layout == "compose" and not a.groups else "process")
        if not recorder:
            raise ConfigError("--record: no recorder available (lff_bringup.bag.recorder_node is not installed)")
        if a.record.exists() and (not a.record.is_dir() or any(a.record.iterdir())):
            raise ConfigError(f"--record {a.record}: exists and is not an empty directory")
    summary = (a.record / "summary.json") if a.record is not None else (a.summary or DEFAULT_SUMMARY)
    try:
        groups = G.make_groups(a.layout, nodes, a.groups)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    if a.groups:
        a.layout = "groups"
    return Plan(a, ros_args, values, nodes, graph_nodes, groups, path, domain, duration, trajectory_s, summary,
                (method["gain.schedule"], method["passivity.method"]), recorder)


def _recorder_exe() -> str | None:
    """``lff-recorder`` on PATH, else beside this interpreter (a venv's bin/ run without activating it)."""
    import shutil

    found = shutil.which("lff-recorder")
    if found:
        return found
    beside = Path(sys.executable).parent / "lff-recorder"
    return str(beside) if beside.is_file() and os.access(beside, os.X_OK) else None


def _recorder_kind(wanted: str = "process") -> str:
    """``tap`` (``lff-recorder`` fed by the bag tap), ``process`` (``lff-recorder``) or ``class``
    (composed): the wanted one when it is available."""
    import importlib.util

    has_process = _recorder_exe() is not None
    if wanted in ("tap", "process") and has_process:
        return wanted
    try:
        if importlib.util.find_spec(G.RECORDER.class_path.split(":")[0]) is not None:
            return "class"
    except (ImportError, ValueError):
        pass
    return "process" if has_process else ""
