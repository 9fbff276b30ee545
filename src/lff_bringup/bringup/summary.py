"""The run summary: per-node rates and late ticks, channel delays, CPU, metrics; printed and written
as summary.json."""

from __future__ import annotations

import json
import math
import os
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from lff_common.realtime import rt_throttling

from . import graph as G
from .runs import RunState

__all__ = ["build_summary", "print_summary", "write_summary", "channel_summary"]


# ------------------------------------------------------------------------------------------- summary
def _rate(stats: Mapping[str, Any], elapsed_s: float | None) -> float | None:
    for key in ("rate_hz", "achieved_rate_hz"):
        if isinstance(stats.get(key), (int, float)):
            return float(stats[key])
    if isinstance(stats.get("period_ms_mean"), (int, float)) and stats["period_ms_mean"] > 0:
        return 1e3 / float(stats["period_ms_mean"])
    if isinstance(stats.get("ticks"), (int, float)) and elapsed_s:
        return float(stats["ticks"]) / elapsed_s
    return None


def channel_summary(stats: Mapping[str, Any]) -> dict[str, Any]:
    """Per direction: configured and measured delay (mean, p50, p99 over the topics) and counters."""
    out: dict[str, Any] = {"topics": G.jsonable(stats)}
    for direction in ("forward", "backward"):
        rows = [r for r in stats.values() if isinstance(r, Mapping) and r.get("direction") == direction]
        if not rows:
            continue

        def agg(key: str, fn: Any = max) -> float | None:
            xs = [float(r[key]) for r in rows if isinstance(r.get(key), (int, float)) and math.isfinite(float(r[key]))]
            return fn(xs) if xs else None

        out[direction] = {
            "configured_delay_ms": (agg("configured_delay_s") or 0.0) * 1e3,
            "measured_delay_mean_ms": None if agg("delay_mean_total_s") is None else agg("delay_mean_total_s") * 1e3,
            "measured_delay_p50_ms": None if agg("delay_p50_s") is None else agg("delay_p50_s") * 1e3,
            "measured_delay_p99_ms": None if agg("delay_p99_s") is None else agg("delay_p99_s") * 1e3,
            "received": int(sum(int(r.get("received", 0)) for r in rows)),
            "forwarded": int(sum(int(r.get("forwarded", 0)) for r in rows)),
            "dropped": int(sum(int(r.get("dropped", 0)) for r in rows)),
        }
    return out


def print_summary(summary: Mapping[str, Any], stream: Any = sys.stdout) -> None:
    w = stream.write
    w(f"lff-bringup: {summary.get('mode')} / {summary.get('layout')} / executor {summary.get('executor')} / "
      f"method {summary.get('method')} / {summary.get('status')}\n")
    rt = summary.get("rt_priority")
    w(f"  scheduling: {f'SCHED_FIFO {rt} for the control threads' if rt else 'normal (SCHED_OTHER)'}"
      f" / recorder {summary.get('recorder') or 'none'}\n")
    w(f"  run {summary.get('run_s', 0.0):.2f} s, CPU {summary.get('cpu_cores', float('nan')):.2f} cores\n")
    w(f"  {'node':20s} {'rate Hz':>8s} {'p50 ms':>7s} {'p99 ms':>7s} {'max ms':>7s} {'late %':>7s} {'missed':>7s} {'rejected':>8s}\n")
    for name, row in summary.get("nodes", {}).items():
        def f(key: str, fmt: str = "7.3f", scale: float = 1.0) -> str:
            v = row.get(key)
            return format(v * scale, fmt) if isinstance(v, (int, float)) else " " * int(fmt.split(".")[0] or 7) + "-"
        w(f"  {name:20s} {f('rate_hz', '8.1f')} {f('period_ms_p50')} {f('period_ms_p99')} {f('period_ms_max')} "
          f"{f('late_fraction', '7.3f', 100.0)} {f('missed_ticks', '7.0f')} {f('rejected_samples', '8.0f')}\n")
    ch = summary.get("channel", {})
    for direction in ("forward", "backward"):
        d = ch.get(direction)
        if d:
            w(f"  channel {direction}: configured {d['configured_delay_ms']:.2f} ms, measured mean "
              f"{_fmt(d.get('measured_delay_mean_ms'))} ms (p99 {_fmt(d.get('measured_delay_p99_ms'))}), "
              f"received {d['received']}, forwarded {d['forwarded']}, dropped {d['dropped']}\n")
    m = summary.get("metrics") or {}
    if "rmse_free_N" in m:
        w(f"  RMSE(F_e - F_h): free {m['rmse_free_N']:.3f} N, contact {m['rmse_contact_N']:.3f} N; "
          f"peak F_e {m['peak_fe_N']:.2f} N, stable {m['stable']}, contact episodes {m['contact_episodes']}, "
          f"passivity violation {m['passivity_violation_J']:.4f} J"
          + (f", x_cmd drift {m['x_cmd_drift_mm']:.2f} mm" if m.get("x_cmd_drift_mm") is not None else "") + "\n")
    if summary.get("failure"):
        w(f"  FAILED: {summary['failure']}\n")


def _fmt(v: Any) -> str:
    return f"{v:.2f}" if isinstance(v, (int, float)) else "-"


def write_summary(path: Path, summary: Mapping[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(G.jsonable(summary), indent=2) + "\n")



def build_summary(state: RunState) -> dict[str, Any]:
    plan = state.plan
    run_s = (state.t_end or time.monotonic()) - (state.t_run or state.t_start)
    nodes = {}
    for name, st in state.node_stats.items():
        if name == "channel":
            nodes[name] = {k: v for k, v in st.items() if not isinstance(v, Mapping)}
        else:
            nodes[name] = dict(st)
        if name in state.cpu:
            nodes[name]["cpu_percent"] = 100.0 * state.cpu[name]
    channel_stats = state.node_stats.get("channel", {})
    routes = {k: v for k, v in channel_stats.items() if isinstance(v, Mapping)}
    cpu_cores = sum(v for v in state.cpu.values() if math.isfinite(v)) if state.cpu else math.nan
    return {
        "status": state.status,
        "failure": state.failure or None,
        "mode": plan.args.mode,
        "layout": plan.args.layout,
        "executor": plan.args.executor,
        "recorder": {"class": "composed", "process": "process", "tap": "tap"}.get(plan.recorder) if plan.recorder else None,
        "rt_priority": plan.rt_priority,
        "realtime": {"requested": plan.args.rt_priority, "priority": plan.rt_priority, "reason": plan.rt_reason,
                     "control_thread": state.extra.get("realtime"), "rt_throttling": rt_throttling()},
        "only": plan.args.only,
        "method": f"{plan.method[0]}/{plan.method[1]}",
        "method_name": plan.args.method,
        "config": str(plan.config_path) if plan.config_path else None,
        "sets": plan.args.sets,
        "ros_args": plan.ros_args,
        "domain_id": plan.domain_id if plan.domain_id is not None else os.environ.get("ROS_DOMAIN_ID"),
        "planned_duration_s": plan.duration_s,
        "run_s": run_s,
        "nodes": nodes,
        "cpu_cores": cpu_cores,
        "cpu_per_process": state.cpu,
        "channel": channel_summary(routes) if routes else {},
        "metrics": state.metrics,
        "record_dir": str(plan.args.record) if plan.args.record else None,
        **{k: v for k, v in state.extra.items() if k in ("escalations", "leftover_pids", "exits", "log_dir", "fault_grace", "stop_s",
                                                   "stop_fade", "tap", "console_tap_stats", "recorder_failure", "recorder_drain", "rt")},
    }
