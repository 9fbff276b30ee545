"""``lff-bringup``: start the lff graph from one YAML without ``ros2 launch`` (docs/bringup.md).

    lff-bringup [--config FILE] [--mode sim|hardware] [--method NAME] [--duration S] [--record DIR]
                [--domain-id N] [--compose|--isolate] [--only master|slave|channel[,..]]
                [--set node.param=value ...] [--executor events|single] [--summary PATH] [--ros-args ...]

Order of a run:
 1. Validate everything first (config file, ``--set``, ``--method``, ranges; ``resolve_graph``): any
    error -> a one-line message and exit 2, before any node exists.
 2. Start the nodes: ``--compose`` (default) builds them in this process on one EventsExecutor and a private
    Context; ``--isolate`` starts one process per node (``python -m lff_bringup.bringup.graph run NODE --ros-args
    -r __node:=NAME --params-file TMP.yaml ...``), each in its own process group.
 3. Wait, bounded, until every endpoint of the graph's key topics is seen (a small monitor node of
    bringup queries the graph); with ``--record`` the recorder is started first and waited for too.
    Hardware mode: the start-up check refuses missing driver inputs and unexpected frame ids.
 4. Run: sim until the device sim's trajectory is finished (or ``--duration``); hardware until Ctrl-C.
    A dead node process (isolate) or a raising callback (compose) stops everything: exit 1 naming it.
 5. Stop cleanly (SIGINT, SIGTERM, SIGKILL with timeouts; no process left) and print / write the summary.

Exit codes: 0 run completed or stopped by SIGINT/SIGTERM, 1 a node failed (or the trajectory did not
finish within twice its planned time), 2 invalid configuration or
usage, 3 start-up check failed (peers not matched in time, hardware inputs missing or wrongly framed).
"""


from __future__ import annotations

import os
import sys
from collections.abc import Sequence

from lff_common.realtime import DEFAULT_RT_PRIORITY, reset_inherited_realtime, rt_overcommitted, rt_permitted

from ..config import ConfigError
from .compose import run_compose
from .console_proc import CONSOLE_TAP_BYTES, CONSOLE_TAP_TOPICS, start_console, stop_console
from .isolate import run_isolate
from .monitor import live_metrics
from .plan import EXIT_CONFIG, EXIT_OK, EXIT_STARTUP, Plan, StartupError, log, parse_args, prepare
from .runs import RunState, StopFlag
from .summary import build_summary, print_summary, write_summary

__all__ = ["main", "parse_args", "prepare", "Plan", "StartupError", "live_metrics"]


def main(argv: Sequence[str] | None = None) -> int:
    try:
        plan = prepare(argv)
    except ConfigError as exc:
        print(f"lff-bringup: error: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    if plan.domain_id is not None:
        os.environ["ROS_DOMAIN_ID"] = str(plan.domain_id)
    inherited = reset_inherited_realtime()  # before rclpy starts any thread
    if inherited:
        log(f"inherited {inherited} reset to SCHED_OTHER: only the control threads run real time (--rt-priority)")
    # Real time: only the control threads, set once the nodes exist (compose.py, graph.run_node); here only
    # whether the machine permits it. auto falls back to normal scheduling and says so.
    requested = plan.args.rt_priority
    overcommit = rt_overcommitted(max(1, len(plan.groups)))  # compose: one process
    if requested == "auto":
        ok, why = rt_permitted(DEFAULT_RT_PRIORITY)
        if ok and overcommit:
            ok, why = False, f"{overcommit}; --rt-priority N to force it"
        plan.rt_priority, plan.rt_reason = (DEFAULT_RT_PRIORITY if ok else 0), f"auto: {why}"
    elif requested:
        ok, why = rt_permitted(int(requested))
        if not ok:
            print(f"lff-bringup: error: --rt-priority {requested}: {why}", file=sys.stderr)
            return EXIT_CONFIG
        plan.rt_priority, plan.rt_reason = int(requested), f"--rt-priority {requested}"
        if overcommit:
            log(f"warning: --rt-priority {requested}: {overcommit} (--rt-priority auto would run them at normal "
                "scheduling)")
    else:
        plan.rt_priority, plan.rt_reason = 0, "--rt-priority 0"
    log(f"scheduling: SCHED_FIFO {plan.rt_priority} for the control threads, the DDS receive and event threads one below, "
        "the other threads SCHED_OTHER "
        f"({plan.rt_reason})" if plan.rt_priority else f"scheduling: normal (SCHED_OTHER) ({plan.rt_reason})")
    stop = StopFlag()
    state = RunState(plan, stop)
    log(f"{plan.args.mode} / {plan.args.layout} / method {plan.method[0]}/{plan.method[1]} / nodes "
        f"{', '.join(n.name for n in plan.nodes)}" + (f" / recording to {plan.args.record}" if plan.args.record else ""))
    if plan.args.check:
        from .check import run_check

        code = EXIT_STARTUP
        try:
            code = run_check(plan, stop)
        finally:
            if code != EXIT_OK or plan.args.check_only or stop.is_set():
                stop.restore()
        if code != EXIT_OK or plan.args.check_only or stop.is_set():
            return code
        log("bring-up check passed: closing the loop")
    console = None
    if plan.args.console is not None:  # (after a passed check: the check runs no node the console shows)
        console_tap = None
        if plan.args.layout == "compose":
            # the console reads the state topics from shared memory, not over DDS (no remote reader on them
            # for the control process to serve: docs/console.md, "Costs")
            from lff_bringup.bag.tap import TapError, TapRing

            try:
                console_tap = state.extra["console_tap"] = TapRing(capacity=CONSOLE_TAP_BYTES, only=CONSOLE_TAP_TOPICS)
            except TapError as exc:
                log(f"WARNING: no tap for the console ({exc}): it reads the state topics over DDS")
        console = start_console(plan.args.console, ros_args=plan.ros_args,
                                tap=str(console_tap.path) if console_tap is not None else None,
                                foxglove=getattr(plan.args, "console_foxglove", None))
    try:
        code = run_compose(state) if plan.args.layout == "compose" else run_isolate(state)  # isolate/split/groups
    finally:
        stop.restore()
        if console is not None:
            stop_console(console)
        if state.extra.get("console_tap") is not None:
            console_tap = state.extra.pop("console_tap")
            state.extra["console_tap_stats"] = console_tap.stats()
            console_tap.close()
            console_tap.unlink()
    if stop.is_set() and not state.failure:
        state.status = f"stopped by {stop.signal_name}"
    summary = build_summary(state)
    try:
        write_summary(plan.summary_path, summary)
    except OSError as exc:
        log(f"cannot write {plan.summary_path}: {exc}")
    if not plan.args.quiet:
        print_summary(summary)
    log(f"summary written to {plan.summary_path}")
    return code


def cli() -> None:
    sys.exit(main())


if __name__ == "__main__":
    cli()
