"""``lff-analyze BAG [BAG ...] --out DIR [--remap role:=/topic ...]``: metrics and figures from bags.

For each bag: the topics are read into numpy (:class:`lff_bringup.bag.reader.BagReader`), put on one time base
and turned into the series the offline experiment uses (``t, x_d, x_m, x_s, v_m, f_h, f_e, f_c, f_m,
alpha, alpha_dot, gamma, phase_contact, ...``); the metrics are computed exactly as the offline lockstep and
the live bringup summary compute them (:func:`lff_bringup.offline.lockstep.compute_run_metrics` ->
:func:`lff_bringup.offline.metrics.summarize`), plus the measured channel delay and the passivity controllers'
activity. Written to ``DIR``: ``metrics.json`` (one entry per bag), ``<label>.png`` (Figs. 4-14 layout)
and ``fig15.png`` (normalised RMSE per phase, all bags side by side).

Time base (as ``lff-bringup`` does it): the master controller's ticks (``/lff/master/state`` header stamps);
slave samples are interpolated linearly at those times by their own stamps, the trajectory phase is the
operator target's sample at or after each tick; ticks outside the slave's time span are cut. Phases come
from ``/lff/operator/target`` when recorded, else from the force threshold (``metrics.contact_mask``).

Parameters: the values recorded by the recorder on ``/lff/recorder/parameters`` (``ros__parameters``
documents), completed with the nodes' declared defaults. The passivity-violation figure uses the device
model M, B, Coulomb of ``master_device_sim`` when recorded, else the controller's model
(``passivity.model_mass``, ``passivity.model_damping``, no Coulomb). ``/parameter_events`` changes during
the run are listed in ``parameter_changes`` (the metrics use the values at start).

Bags with other topic names (e.g. a hardware setup) are read with ``--remap role:=/topic``; roles are the
keys of :data:`ROLES`. Without ``/lff/master/state`` the series fall back to the raw topics (F/T wrench,
device twist, port energies' positions); alpha and gamma are then unknown (zero, flagged in ``sources``).
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from lff_bringup.bag import BagError, BagReader
from lff_bringup.offline.metrics import MetricParams

__all__ = ["ROLES", "Run", "load_run", "run_metrics", "analyze", "write_run_bag", "main"]

ROLES: dict[str, str] = {
    "master_state": "/lff/master/state",
    "slave_state": "/lff/slave/state",
    "operator_target": "/lff/operator/target",
    "channel_stats": "/lff/channel/stats",
    "ft_wrench": "/lff/master/ft_wrench",
    "device_twist": "/lff/master/device_twist",
    "force_command": "/lff/master/force_command",
    "master_to_slave_energy": "/lff/master/to_slave/energy",
    "slave_from_master_energy": "/lff/slave/from_master/energy",
    "slave_to_master_energy": "/lff/slave/to_master/energy",
    "master_from_slave_energy": "/lff/master/from_slave/energy",
    "slave_wrench": "/lff/slave/to_master/wrench",
    "slave_twist": "/lff/slave/to_master/twist",
    "slave_coupling_wrench": "/lff/slave/to_master/coupling_wrench",
    "master_from_slave_wrench": "/lff/master/from_slave/wrench",
    "parameters": "/lff/recorder/parameters",
    "parameter_events": "/parameter_events",
}
_NODE_KEYS = ("master_controller", "master_device_sim", "channel", "slave")
_AXES = ("x", "y", "z")


@dataclass
class Run:
    """One bag turned into experiment series."""

    bag: str
    label: str
    series: dict[str, np.ndarray]
    values: dict[str, dict[str, Any]]
    method: str
    sources: dict[str, str] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)
    wall_position: float | None = None


# --------------------------------------------------------------------------- helpers


def parse_remaps(items: Sequence[str]) -> dict[str, str]:
    """``["role:=/topic", ...]`` -> ``{role: topic}``; unknown roles raise ValueError."""
    out: dict[str, str] = {}
    for item in items:
        if ":=" not in item:
            raise ValueError(f"--remap expects role:=/topic, got {item!r}")
        role, topic = item.split(":=", 1)
        role = role.strip()
        if role not in ROLES:
            raise ValueError(f"--remap: unknown role {role!r}; roles: {', '.join(ROLES)}")
        out[role] = topic.strip()
    return out


def _stamp_ns(cols: Mapping[str, np.ndarray], prefix: str = "header.stamp") -> np.ndarray | None:
    sec, nsec = cols.get(f"{prefix}.sec"), cols.get(f"{prefix}.nanosec")
    if sec is None or nsec is None:
        return None
    t = sec.astype(np.int64) * 1_000_000_000 + nsec.astype(np.int64)
    if t.size and int(np.max(t)) <= 0:
        return None  # unstamped messages
    return t


class _Clock:
    """Times as float seconds relative to one integer-nanosecond origin (float64 epoch seconds would
    only resolve ~0.2 us and bend dt)."""

    def __init__(self) -> None:
        self.origin: int | None = None

    def s(self, ns: np.ndarray) -> np.ndarray:
        if self.origin is None:
            self.origin = int(ns.min()) if ns.size else 0
        return (ns.astype(np.int64) - self.origin).astype(np.float64) * 1e-9

    def stamp(self, cols: Mapping[str, np.ndarray]) -> np.ndarray:
        ns = _stamp_ns(cols)
        return self.s(ns if ns is not None else cols["log_time"].astype(np.int64))

    def recv(self, cols: Mapping[str, np.ndarray]) -> np.ndarray:
        return self.s(cols["log_time"].astype(np.int64))


def _dof(a: np.ndarray | None, dof: int) -> np.ndarray | None:
    if a is None:
        return None
    if a.dtype == object:
        return np.array([(float(v[dof]) if len(v) > dof else math.nan) for v in a], dtype=float)
    if a.ndim == 2:
        return a[:, dof].astype(float) if a.shape[1] > dof else np.full(a.shape[0], math.nan)
    return a.astype(float)


def _wrench(cols: Mapping[str, np.ndarray], dof: int) -> np.ndarray | None:
    """Axis ``dof`` of a WrenchStamped, a Wrench or a driver's Float64MultiArray (one value per axis, in lff's
    order) column set; None when the columns are none of them."""
    part, axis = ("force", _AXES[dof]) if dof < 3 else ("torque", _AXES[dof - 3])
    for name in (f"wrench.{part}.{axis}", f"{part}.{axis}"):
        if name in cols:
            return cols[name].astype(float)
    return _dof(cols.get("data"), dof)


def _twist(cols: Mapping[str, np.ndarray], dof: int) -> np.ndarray | None:
    """Axis ``dof`` of a Twist or a TwistStamped column set; None when the columns are neither."""
    part, axis = ("linear", _AXES[dof]) if dof < 3 else ("angular", _AXES[dof - 3])
    for name in (f"{part}.{axis}", f"twist.{part}.{axis}"):
        if name in cols:
            return cols[name].astype(float)
    return None


def _interp(ts: np.ndarray, y: np.ndarray, t: np.ndarray) -> np.ndarray:
    if ts.size == 0:
        return np.full(t.size, np.nan)
    o = np.argsort(ts, kind="stable")
    return np.interp(t, ts[o], y[o].astype(float))


def _hold_next(ts: np.ndarray, y: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The sample at or after each t (what lff-bringup uses for the phase)."""
    o = np.argsort(ts, kind="stable")
    idx = np.clip(np.searchsorted(ts[o], t), 0, ts.size - 1)
    return y[o][idx]


def _node_key(name: str) -> str:
    return name.strip("/").split("/")[-1]


def _flatten(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in tree.items():
        if isinstance(v, Mapping):
            out.update(_flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _parameter_value(pv: Any) -> Any:
    t = int(pv.type)
    return {1: lambda: bool(pv.bool_value), 2: lambda: int(pv.integer_value), 3: lambda: float(pv.double_value),
            4: lambda: str(pv.string_value), 5: lambda: [int(b) for b in pv.byte_array_value],
            6: lambda: [bool(b) for b in pv.bool_array_value], 7: lambda: [int(v) for v in pv.integer_array_value],
            8: lambda: [float(v) for v in pv.double_array_value],
            9: lambda: [str(v) for v in pv.string_array_value]}.get(t, lambda: None)()


def _defaults(node: str) -> dict[str, Any]:
    try:
        from lff_bringup.config import NODE_SPECS
    except Exception:  # noqa: BLE001
        return {}
    return {spec.name: spec.default for spec in NODE_SPECS.get(node, [])}


# --------------------------------------------------------------------------- loading


def _recorded_parameters(reader: BagReader, topic: str) -> tuple[dict[str, dict[str, Any]], dict[str, str]]:
    """{node key: flat params} from the recorder's snapshots (and the full node name of each key)."""
    values: dict[str, dict[str, Any]] = {}
    names: dict[str, str] = {}
    if topic not in reader.topics:
        return values, names
    cols = reader.arrays(topic)
    for text in cols.get("data", []):
        try:
            doc = yaml.safe_load(str(text))
        except yaml.YAMLError:
            continue
        if not isinstance(doc, dict):
            continue
        for node, body in doc.items():
            if isinstance(body, dict) and isinstance(body.get("ros__parameters"), dict):
                key = _node_key(str(node))
                values[key] = _flatten(body["ros__parameters"])
                names[key] = str(node)
    return values, names


def _parameter_changes(reader: BagReader, topic: str, t0_ns: int) -> list[dict[str, Any]]:
    if topic not in reader.topics or not reader.topics[topic]["count"]:
        return []
    raw = reader.raw(topic)
    out = []
    for lt, msg in zip(raw.log_time, reader.messages(topic)):
        for kind, params in (("new", msg.new_parameters), ("changed", msg.changed_parameters),
                             ("deleted", msg.deleted_parameters)):
            if kind == "new":
                continue  # declarations at node start, not live changes
            for p in params:
                out.append({"t": (int(lt) - t0_ns) * 1e-9, "node": msg.node, "name": p.name, "kind": kind,
                            "value": _parameter_value(p.value)})
    return out


def load_run(bag: str | Path, *, remap: Mapping[str, str] | None = None, dof: int = 0,
             label: str | None = None) -> Run:
    """Read one bag into experiment series (see the module docstring)."""
    topics = {**ROLES, **(remap or {})}
    reader = BagReader(bag)
    have = {role: t for role, t in topics.items() if t in reader.topics and reader.topics[t]["count"] > 0}
    sources: dict[str, str] = {}
    cols: dict[str, dict[str, np.ndarray]] = {}

    def get(role: str) -> dict[str, np.ndarray] | None:
        if role not in have:
            return None
        if role not in cols:
            cols[role] = reader.arrays(have[role])
        return cols[role]

    rec_values, node_names = _recorded_parameters(reader, topics["parameters"])
    s: dict[str, np.ndarray] = {}
    clk = _Clock()
    ms = get("master_state")
    if ms is not None:
        t = clk.stamp(ms)
        sources["timeline"] = have["master_state"]
        for key, fld in (("f_h", "f_h"), ("alpha", "alpha"), ("alpha_dot", "alpha_dot"), ("gamma", "gamma"),
                         ("f_m", "f_m"), ("v_m", "velocity"), ("x_m", "position"), ("f_e_received", "f_e"),
                         ("beta", "beta"), ("p_obs", "p_obs"), ("e_obs_gain", "e_obs_gain"), ("w_m", "e_obs_channel"),
                         ("force_command", "force_command"), ("pc_active", "pc_active")):
            v = _dof(ms.get(fld), dof)
            if v is not None:
                s[key] = v
                sources[key] = f"{have['master_state']}:{fld}"
    else:
        ft = get("ft_wrench")
        if ft is None:
            raise BagError(f"{bag}: neither {topics['master_state']} nor {topics['ft_wrench']} recorded "
                           "(use --remap master_state:=... or ft_wrench:=...)")
        t = clk.stamp(ft)
        sources["timeline"] = have["ft_wrench"]
        s["f_h"] = _wrench(ft, dof)
        sources["f_h"] = f"{have['ft_wrench']}:wrench"
        tw = get("device_twist")
        if tw is not None:
            s["v_m"] = _interp(clk.recv(tw), _twist(tw, dof), clk.recv(ft))
            sources["v_m"] = f"{have['device_twist']}:linear (receive time)"
        en = get("master_to_slave_energy")
        if en is not None:
            s["x_m"] = _interp(clk.stamp(en), _dof(en["position"], dof), t)
            sources["x_m"] = f"{have['master_to_slave_energy']}:position"
        fm = get("master_from_slave_wrench")
        for key in ("alpha", "alpha_dot", "gamma", "f_m"):
            s[key] = np.zeros(t.size)
            sources[key] = "not recorded (zero)"
        if fm is not None:
            s["f_m"] = _interp(clk.recv(fm), _wrench(fm, dof), clk.recv(ft))
            sources["f_m"] = f"{have['master_from_slave_wrench']}:wrench (F_e received, C2 not applied)"
        for key in ("v_m", "x_m"):
            if key not in s:
                s[key] = np.zeros(t.size)
                sources[key] = "not recorded (zero)"
    if t.size < 2:
        raise BagError(f"{bag}: too few samples on {sources['timeline']} ({t.size})")
    order = np.argsort(t, kind="stable")
    t = t[order]
    s = {k: v[order] for k, v in s.items()}

    ts: np.ndarray | None = None
    ss = get("slave_state")
    if ss is not None:
        ts = clk.stamp(ss)
        for key, fld in (("x_s", "position"), ("f_e", "f_e"), ("f_c", "f_c"), ("v_s", "velocity"),
                         ("w_s", "e_obs_channel"), ("slave_limited", "pc_active")):
            v = _dof(ss.get(fld), dof)
            if v is not None:
                s[key] = _interp(ts, v, t)
                sources[key] = f"{have['slave_state']}:{fld}"
    else:
        sw = get("slave_wrench")
        if sw is not None:
            ts = clk.stamp(sw)
            s["f_e"] = _interp(ts, _wrench(sw, dof), t)
            sources["f_e"] = f"{have['slave_wrench']}:wrench"
        se = get("slave_to_master_energy")
        if se is not None:
            te = clk.stamp(se)
            ts = te if ts is None else ts
            s["x_s"] = _interp(te, _dof(se["position"], dof), t)
            sources["x_s"] = f"{have['slave_to_master_energy']}:position"
        sc = get("slave_coupling_wrench")
        if sc is not None:
            s["f_c"] = _interp(clk.stamp(sc), _wrench(sc, dof), t)
            sources["f_c"] = f"{have['slave_coupling_wrench']}:wrench"
    if "f_e" not in s:
        raise BagError(f"{bag}: no environment force (F_e): record {topics['slave_state']} or {topics['slave_wrench']}")
    s.setdefault("x_s", np.full(t.size, np.nan))
    s.setdefault("f_c", np.zeros(t.size))

    tg = get("operator_target")
    if tg is not None:
        tt = clk.stamp(tg)
        s["x_d"] = _interp(tt, tg["position"].astype(float), t)
        sources["x_d"] = f"{have['operator_target']}:position"
        phase = np.char.equal(np.asarray(tg["phase"]).astype(str), "contact").astype(float)
        s["phase_contact"] = _hold_next(tt, phase, t)
        sources["phase_contact"] = f"{have['operator_target']}:phase"
    else:
        sources["phase_contact"] = "force threshold (no operator target recorded)"

    # parameters: recorded values + declared defaults (needed for the trajectory window below)
    values: dict[str, dict[str, Any]] = {}
    for node in _NODE_KEYS:
        values[node] = {**_defaults(node), **rec_values.get(node, {})}

    # ticks outside the slave's time span cannot be interpolated honestly; with the operator target, only
    # the trajectory's own span counts and t = 0 is the trajectory's start (both as lff-bringup does)
    keep = np.ones(t.size, dtype=bool)
    if ts is not None and ts.size:
        keep &= (t >= ts.min()) & (t <= ts.max())
    window = _trajectory_window(tg, clk, values["master_device_sim"]) if tg is not None else None
    if window is not None:
        keep &= (t >= window[0]) & (t < window[1])
        sources["window"] = (f"trajectory span from {have['operator_target']} "
                             f"(from trajectory time 0), {window[1] - window[0]:.3f} s")
    t = t[keep]
    s = {k: v[keep] for k, v in s.items()}
    t_first = window[0] if window is not None else (float(t[0]) if t.size else 0.0)
    s["t"] = t - t_first
    t_abs0 = (clk.origin or 0) * 1e-9 + t_first

    # the device model for the passivity figure
    extra_nodes = {k: v for k, v in rec_values.items() if k not in _NODE_KEYS}
    mc = values["master_controller"]
    if "master_device_sim" in rec_values:
        device_source = f"{node_names['master_device_sim']} device.mass/damping/coulomb"
    else:
        dv = values["master_device_sim"]
        dv["device.mass"] = float(mc.get("passivity.model_mass", dv.get("device.mass", 4.0)))
        dv["device.damping"] = float(mc.get("passivity.model_damping", dv.get("device.damping", 2.0)))
        dv["device.coulomb"] = 0.0
        device_source = ("master_controller passivity.model_mass/model_damping (no Coulomb)"
                         if "master_controller" in rec_values else "declared defaults, Coulomb 0 (no parameters recorded)")
    method = str(mc.get("passivity.method", ""))
    if "master_controller" not in rec_values:  # not the declared default: what the controller reported
        method = "unknown"
        states = ms.get("passivity_method") if ms is not None else None
        if states is not None and len(states):
            vals, counts = np.unique(np.asarray(states).astype(str), return_counts=True)
            method = str(vals[int(np.argmax(counts))]) or "unknown"
    mc["passivity.method"] = method

    wall = None
    sv = values["slave"]
    if "slave" in rec_values and bool(sv.get("wall.enabled", True)) and sv.get("mode", "sim") == "sim":
        wall = float(sv["wall.position"])
    name = label or Path(bag).resolve().name
    run = Run(str(bag), name, s, values, method, sources, wall_position=wall)
    run.extra = {
        "topics": {t_: int(info["count"]) for t_, info in sorted(reader.topics.items())},
        "roles": have,
        "device_model_source": device_source,
        "parameters_recorded": sorted(node_names.values()),
        "other_nodes": sorted(extra_nodes),
        "parameter_changes": _parameter_changes(reader, topics["parameter_events"], (clk.origin or 0) + int(round(t_first * 1e9))),
        "delay": _delays(reader, topics, cols, get),
        "channel_stats": _channel_stats(reader, topics),
        "start_time_s": t_abs0,
    }
    return run


def _trajectory_window(tg: Mapping[str, np.ndarray], clk: _Clock, device_values: Mapping[str, Any]) -> tuple[float, float] | None:
    """The scripted trajectory's span on the stamp clock, from the operator targets (the span lff-bringup's
    summary uses): with ``trajectory_time`` recorded, from the first target inside the trajectory minus its
    trajectory time to one tick after the last target inside it. Older bags (no such field, one target
    per device tick): from the target ``rest + 1`` ticks before the first that moves, to one tick after the
    target ``duration - rest`` ticks after it."""
    try:
        from lff_master.params import trajectory_from_values

        traj = trajectory_from_values(device_values)
        dt = 1.0 / float(device_values["rate_hz"])
    except Exception:  # noqa: BLE001 - not our device sim's parameters
        return None
    stamps = clk.stamp(tg)  # messages are in receive order, as lff-bringup buffers them
    if "trajectory_time" in tg:
        tt = np.asarray(tg["trajectory_time"], dtype=float)
        inside = np.flatnonzero(np.isfinite(tt) & (tt >= 0.0) & (tt < float(traj.duration_s)))
        if inside.size == 0:
            return None
        return float(stamps[inside[0]] - tt[inside[0]]), float(stamps[inside[-1]]) + dt
    moving = np.flatnonzero((tg["position"] != 0.0) | (tg["velocity"] != 0.0))
    if moving.size == 0:
        return None
    i = int(moving[0])
    rest = float(traj.start_rest_s)
    # the target of trajectory time 0, counted in ticks (wall seconds would be wrong when ticks run late)
    i0 = i - int(round(rest / dt)) - 1
    t0 = float(stamps[i0]) if i0 >= 0 else float(stamps[i]) - rest - dt
    end_index = i + int(round((float(traj.duration_s) - rest) / dt)) - 1
    if 0 <= end_index < stamps.size:
        return t0, float(stamps[end_index]) + dt
    return t0, t0 + float(traj.duration_s)


def _seq_delay(a: Mapping[str, np.ndarray] | None, b: Mapping[str, np.ndarray] | None) -> dict[str, Any] | None:
    """Delay between the same ``seq`` leaving one side and arriving at the other (recorder receive times)."""
    if a is None or b is None or "seq" not in a or "seq" not in b:
        return None
    sa, ta = a["seq"].astype(np.int64), a["log_time"].astype(np.int64)
    sb, tb = b["seq"].astype(np.int64), b["log_time"].astype(np.int64)
    ua, ia = np.unique(sa, return_index=True)
    ub, ib = np.unique(sb, return_index=True)
    common, ca, cb = np.intersect1d(ua, ub, return_indices=True)
    if common.size == 0:
        return {"matched": 0}
    d = (tb[ib[cb]] - ta[ia[ca]]) * 1e-9
    span = (int(ua.min()), int(ua.max()))
    sent_in_span = int(np.count_nonzero((ua >= max(span[0], int(ub.min()))) & (ua <= min(span[1], int(ub.max())))))
    return {
        "matched": int(common.size),
        "mean_s": float(np.mean(d)), "p50_s": float(np.percentile(d, 50)), "p99_s": float(np.percentile(d, 99)),
        "min_s": float(np.min(d)), "max_s": float(np.max(d)),
        "not_arrived": int(max(sent_in_span - common.size, 0)),
    }


def _delays(reader: BagReader, topics: Mapping[str, str], cols: dict[str, Any], get: Any) -> dict[str, Any]:
    out: dict[str, Any] = {}
    fwd = _seq_delay(get("master_to_slave_energy"), get("slave_from_master_energy"))
    bwd = _seq_delay(get("slave_to_master_energy"), get("master_from_slave_energy"))
    if fwd is not None:
        out["forward_seq"] = fwd
    if bwd is not None:
        out["backward_seq"] = bwd
    if fwd and bwd and fwd.get("matched") and bwd.get("matched"):
        out["round_trip_mean_s"] = fwd["mean_s"] + bwd["mean_s"]
    return out


def _channel_stats(reader: BagReader, topics: Mapping[str, str]) -> dict[str, Any]:
    """Per direction: the channel's own report (configured delay, mean of its measured means, counts)."""
    topic = topics["channel_stats"]
    if topic not in reader.topics or not reader.topics[topic]["count"]:
        return {}
    msgs = reader.messages(topic)
    per: dict[str, dict[str, list[float]]] = {}
    last: dict[str, dict[str, Any]] = {}
    for m in msgs:
        for i, name in enumerate(m.topics):
            d = m.directions[i] if i < len(m.directions) else "?"
            e = per.setdefault(d, {"configured": [], "mean": [], "p99": []})
            e["configured"].append(float(m.configured_delay[i]))
            if i < len(m.measured_delay_mean) and math.isfinite(float(m.measured_delay_mean[i])):
                e["mean"].append(float(m.measured_delay_mean[i]))
                e["p99"].append(float(m.measured_delay_p99[i]))
            last.setdefault(d, {})[name] = {"received": int(m.received[i]), "forwarded": int(m.forwarded[i]),
                                            "dropped": int(m.dropped[i])}
    out = {}
    for d, e in per.items():
        out[d] = {
            "configured_delay_s": float(np.median(e["configured"])) if e["configured"] else math.nan,
            "measured_delay_mean_s": float(np.mean(e["mean"])) if e["mean"] else math.nan,
            "measured_delay_p99_max_s": float(np.max(e["p99"])) if e["p99"] else math.nan,
            "reports": len(e["configured"]),
            "counts": last.get(d, {}),
        }
    return out


# --------------------------------------------------------------------------- metrics


def run_metrics(run: Run, params: MetricParams = MetricParams()) -> dict[str, Any]:
    """The per-run metrics: :func:`lockstep.compute_run_metrics` on the run's series (as lff-bringup and
    lff-experiment compute them) plus delay, controller activity and bookkeeping."""
    from lff_bringup.offline.lockstep import SimResult, compute_run_metrics

    s = run.series
    core = {k: s[k] for k in ("t", "f_h", "f_e", "x_m", "x_s", "gamma", "f_c", "v_m", "alpha", "alpha_dot", "f_m")
            if k in s}
    for k in ("alpha_dot",):
        core.setdefault(k, np.zeros(s["t"].size))
    if "phase_contact" in s:
        core["phase_contact"] = s["phase_contact"]
    metrics = compute_run_metrics(SimResult(values=run.values, series=core), params)
    metrics["samples"] = int(s["t"].size)
    metrics["duration_s"] = float(s["t"][-1] - s["t"][0]) if s["t"].size else 0.0
    metrics["method"] = run.method
    pc: dict[str, float] = {"gain_port_gamma_active_fraction": float(metrics["pc_active_fraction"])}
    if "pc_active" in s:
        pc["gain_port_pc_active_fraction"] = float(np.mean(s["pc_active"] > 0.5))
    if "beta" in s:
        pc["master_channel_pc_active_fraction"] = float(np.mean(s["beta"] > 0.0))
        pc["master_channel_beta_max_Ns_m"] = float(np.max(s["beta"], initial=0.0))
    if "slave_limited" in s:
        pc["slave_channel_pc_active_fraction"] = float(np.mean(s["slave_limited"] > 0.5))
    pc["gamma_max_Ns_m"] = float(np.max(s["gamma"], initial=0.0)) if "gamma" in s else 0.0
    metrics["pc_activity"] = pc
    return metrics


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.floating, float)):
        f = float(obj)
        return f if math.isfinite(f) else None
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    return obj


def _safe_name(label: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", label).strip("_") or "run"


def analyze(bags: Sequence[str | Path], out: str | Path, *, remap: Mapping[str, str] | None = None, dof: int = 0,
            labels: Sequence[str] | None = None, figures: bool = True,
            params: MetricParams = MetricParams()) -> dict[str, Any]:
    """Analyse ``bags`` into ``out`` (metrics.json, per-bag PNG, fig15.png); returns the metrics document."""
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    runs_doc = []
    results = []
    used: set[str] = set()
    for i, bag in enumerate(bags):
        label = labels[i] if labels and i < len(labels) else None
        run = load_run(bag, remap=remap, dof=dof, label=label)
        name = _safe_name(run.label)
        while name in used:
            name += "_"
        used.add(name)
        metrics = run_metrics(run, params)
        entry: dict[str, Any] = {
            "bag": str(Path(bag).resolve()), "label": run.label, "method": run.method, "metrics": metrics,
            "delay": run.extra["delay"], "channel_stats": run.extra["channel_stats"], "sources": run.sources,
            "device_model_source": run.extra["device_model_source"],
            "parameters_recorded": run.extra["parameters_recorded"],
            "parameter_changes": run.extra["parameter_changes"], "topics": run.extra["topics"],
        }
        if figures:
            from lff_bringup.offline.plots import plot_run

            png = plot_run(run.series, f"{run.label} ({run.method})", out_dir / f"{name}.png",
                           wall_position=run.wall_position)
            entry["figure"] = png.name
        runs_doc.append(entry)
        results.append({"label": run.label, **metrics})
    doc: dict[str, Any] = {"runs": runs_doc, "metric_params": vars(params) if hasattr(params, "__dict__") else {}}
    if figures and results:
        from lff_bringup.offline.plots import plot_fig15

        doc["fig15"] = plot_fig15(results, out_dir / "fig15.png").name
    (out_dir / "metrics.json").write_text(json.dumps(_jsonable(doc), indent=2) + "\n")
    return doc


def write_run_bag(
    path: str | Path, series: Mapping[str, np.ndarray], values: Mapping[str, Mapping[str, Any]], *,
    t0_ns: int = 1_700_000_000_000_000_000, delay_s: tuple[float, float] = (0.015, 0.015),
    compression: str = "zstd", parameter_changes: Sequence[tuple[float, str, str, float]] = (),
) -> Path:
    """Write experiment series (e.g. a lockstep run) as a bag with the graph's topics; ROS-free.

    Holds ``/lff/master/state``, ``/lff/slave/state``, ``/lff/operator/target`` (one message per sample,
    stamped ``t0_ns + t``), the port energies on both sides of the channel (``seq`` = sample index,
    received ``delay_s`` (forward, backward) later), ``/lff/channel/stats`` at 1 Hz, the parameter snapshot of
    every node in ``values`` and one ``/parameter_events`` message per ``parameter_changes`` entry
    ``(t, node, name, double value)``. Lets the offline runs and tests go through the same analysis as bags.
    """
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    from lff_bringup.bag import BagWriter, MessageDefinitionSource, qos_dict

    src = MessageDefinitionSource()
    store = get_typestore(Stores.ROS2_JAZZY)
    for name in ("MasterState", "SlaveState", "OperatorTarget", "PortEnergy", "ChannelStats"):
        full = f"lff_interfaces/msg/{name}"
        store.register(get_types_from_msg(src.full_text(full)[1], full))
    T = store.types
    Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]

    def ser(msg: Any, typ: str) -> bytes:
        return bytes(store.serialize_cdr(msg, typ))

    def header(ns: int, frame: str) -> Any:
        return Header(Time(ns // 1_000_000_000, ns % 1_000_000_000), frame)

    t = np.asarray(series["t"], dtype=float)
    n = t.size
    z = np.zeros(n)

    def col(key: str) -> np.ndarray:
        return np.asarray(series.get(key, z), dtype=float)

    ns = t0_ns + np.round(t * 1e9).astype(np.int64)
    qos = [qos_dict(reliability=1, durability=2)]
    w = BagWriter(path, compression=compression)
    topics = {
        "ms": w.add_topic("/lff/master/state", "lff_interfaces/msg/MasterState", offered_qos_profiles=qos),
        "ss": w.add_topic("/lff/slave/state", "lff_interfaces/msg/SlaveState", offered_qos_profiles=qos),
        "tg": w.add_topic("/lff/operator/target", "lff_interfaces/msg/OperatorTarget", offered_qos_profiles=qos),
        "fo": w.add_topic("/lff/master/to_slave/energy", "lff_interfaces/msg/PortEnergy", offered_qos_profiles=qos),
        "fi": w.add_topic("/lff/slave/from_master/energy", "lff_interfaces/msg/PortEnergy", offered_qos_profiles=qos),
        "bo": w.add_topic("/lff/slave/to_master/energy", "lff_interfaces/msg/PortEnergy", offered_qos_profiles=qos),
        "bi": w.add_topic("/lff/master/from_slave/energy", "lff_interfaces/msg/PortEnergy", offered_qos_profiles=qos),
        "cs": w.add_topic("/lff/channel/stats", "lff_interfaces/msg/ChannelStats", offered_qos_profiles=qos),
        "pa": w.add_topic("/lff/recorder/parameters", "std_msgs/msg/String", offered_qos_profiles=qos),
        "pe": w.add_topic("/parameter_events", "rcl_interfaces/msg/ParameterEvent", offered_qos_profiles=qos),
    }
    String = T["std_msgs/msg/String"]
    for node, vals in values.items():
        doc = {f"/lff/{node}": {"ros__parameters": _nest(dict(vals))}}
        w.write(topics["pa"], int(ns[0]) - 1_000_000, ser(String(yaml.safe_dump(doc, sort_keys=True)), "std_msgs/msg/String"))
    MS, SS, TG, PE = (T[f"lff_interfaces/msg/{k}"] for k in ("MasterState", "SlaveState", "OperatorTarget", "PortEnergy"))
    CS = T["lff_interfaces/msg/ChannelStats"]
    mc = values.get("master_controller", {})
    method, schedule = str(mc.get("passivity.method", "none")), str(mc.get("gain.schedule", "none"))
    a1 = (lambda v: np.array([v], dtype=np.float64))
    b1 = (lambda v: np.array([bool(v)], dtype=np.bool_))
    x_d, x_m, x_s, v_m, v_s = col("x_d"), col("x_m"), col("x_s"), col("v_m"), col("v_s")
    f_h, f_e, f_c, f_m, fr = col("f_h"), col("f_e"), col("f_c"), col("f_m"), col("f_e_received")
    alpha, alpha_dot, gamma, p_obs = col("alpha"), col("alpha_dot"), col("gamma"), col("p_obs")
    e_gain, beta, w_m, w_s, lim = col("e_obs_gain"), col("beta"), col("w_m"), col("w_s"), col("slave_limited")
    fcmd, phase = col("force_command"), col("phase_contact")
    d_f, d_b = (int(round(d * 1e9)) for d in delay_s)
    pending: list[tuple[int, int, bytes]] = []
    next_stats = int(ns[0]) + 1_000_000_000 if n else 0
    for k in range(n):
        tk = int(ns[k])
        w.write(topics["ms"], tk, ser(MS(header(tk, "master"), k, "active", schedule, method, a1(alpha[k]),
                a1(alpha_dot[k]), a1(gamma[k]), a1(p_obs[k]), a1(e_gain[k]), a1(w_m[k]), a1(beta[k]), a1(f_h[k]),
                a1(fr[k]), a1(f_m[k]), a1(fcmd[k]), a1(x_m[k]), a1(v_m[k]), b1(gamma[k] > 0), 0, ""),
                "lff_interfaces/msg/MasterState"))
        w.write(topics["ss"], tk, ser(SS(header(tk, "slave"), k, "sim", a1(x_m[k]), a1(x_m[k]), a1(x_s[k]),
                a1(v_s[k]), a1(f_c[k]), a1(f_e[k]), a1(w_s[k]), b1(lim[k] > 0.5)), "lff_interfaces/msg/SlaveState"))
        w.write(topics["tg"], tk, ser(TG(header(tk, "world"), x_d[k], 0.0, "contact" if phase[k] > 0.5 else "free",
                0, t[k]), "lff_interfaces/msg/OperatorTarget"))
        fwd = ser(PE(header(tk, "master"), k, a1(0.0), a1(0.0), a1(x_m[k])), "lff_interfaces/msg/PortEnergy")
        bwd = ser(PE(header(tk, "slave"), k, a1(0.0), a1(0.0), a1(x_s[k])), "lff_interfaces/msg/PortEnergy")
        w.write(topics["fo"], tk, fwd)
        w.write(topics["bo"], tk, bwd)
        pending.append((tk + d_f, topics["fi"], fwd))
        pending.append((tk + d_b, topics["bi"], bwd))
        while pending and pending[0][0] <= tk:
            tt, cid, data = pending.pop(0)
            w.write(cid, tt, data)
        if tk >= next_stats:
            tops = ["/lff/master/to_slave/energy", "/lff/slave/to_master/energy"]
            stats = CS(header(tk, ""), tops, ["forward", "backward"], np.array(delay_s), np.array(delay_s),
                       np.array(delay_s), np.array(delay_s), np.array([k, k], dtype=np.uint64),
                       np.array([k, k], dtype=np.uint64), np.zeros(2, dtype=np.uint64))
            w.write(topics["cs"], tk, ser(stats, "lff_interfaces/msg/ChannelStats"))
            next_stats += 1_000_000_000
    for tt, cid, data in sorted(pending):
        w.write(cid, tt, data)
    if parameter_changes:
        Ev = T["rcl_interfaces/msg/ParameterEvent"]
        Par, Val = T["rcl_interfaces/msg/Parameter"], T["rcl_interfaces/msg/ParameterValue"]
        for tc, node, name, value in parameter_changes:
            tk = t0_ns + int(round(tc * 1e9))
            pv = Val(3, False, 0, float(value), "", np.zeros(0, np.uint8), np.zeros(0, np.bool_),
                     np.zeros(0, np.int64), np.zeros(0, np.float64), [])
            ev = Ev(Time(tk // 1_000_000_000, tk % 1_000_000_000), node, [], [Par(name, pv)], [])
            w.write(topics["pe"], tk, ser(ev, "rcl_interfaces/msg/ParameterEvent"))
    w.close()
    return Path(path)


def _nest(flat: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for name in sorted(flat):
        parts = name.split(".")
        cur = out
        for part in parts[:-1]:
            cur = cur.setdefault(part, {})
        cur[parts[-1]] = flat[name]
    return out


def main(argv: Sequence[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="lff-analyze", description=__doc__.split("\n\n")[0],
                                epilog="roles for --remap: " + ", ".join(f"{k} ({v})" for k, v in ROLES.items()))
    p.add_argument("bags", nargs="+", help="bag directories (or .mcap files)")
    p.add_argument("--out", "-o", required=True, help="output directory (metrics.json, PNG figures)")
    p.add_argument("--remap", action="append", default=[], metavar="ROLE:=/TOPIC",
                   help="read a role from another topic (repeatable)")
    p.add_argument("--label", action="append", default=[], help="name of each bag in the figures (in order)")
    p.add_argument("--dof", type=int, default=0, help="degree of freedom to analyse (0 = x)")
    p.add_argument("--no-figures", action="store_true", help="write metrics.json only")
    a = p.parse_args(argv)
    try:
        remap = parse_remaps(a.remap)
        if not 0 <= a.dof < 6:
            raise ValueError("--dof must be 0..5")
        doc = analyze(a.bags, a.out, remap=remap, dof=a.dof, labels=a.label, figures=not a.no_figures)
    except (BagError, ValueError) as exc:
        print(f"lff-analyze: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    for r in doc["runs"]:
        m = r["metrics"]
        print(f"{r['label']}: {r['method']}, {m['duration_s']:.1f} s, nRMSE free {m['nrmse_free']:.3f} / contact "
              f"{m['nrmse_contact']:.3f}, peak F_e {m['peak_fe_N']:.1f} N / F_h {m['peak_fh_N']:.1f} N, "
              f"stable {m['stable']}, violation {m['passivity_violation_J']:.3g} J")
    print(f"wrote {Path(a.out) / 'metrics.json'}")


if __name__ == "__main__":
    main()
