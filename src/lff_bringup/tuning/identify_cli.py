"""``lff-identify BAG [BAG ...] [--out DIR] [--ros-args -r /lff/master/state:=/other]``: the device model of
eq. 6 (M, B, Coulomb friction, F/T sensor bias) from recorded bags, sim or hardware.

Reads, per bag (:class:`lff_bringup.bag.BagReader`), what the device saw: the handle F/T
``/lff/master/ft_wrench`` (WrenchStamped, stamped by the device), its velocity ``/lff/master/device_twist``
(Twist or TwistStamped) and the force command ``/lff/master/force_command`` (WrenchStamped, Wrench or a
driver's Float64MultiArray) (:func:`load_recording` puts them on the device's own
timeline, so late controller ticks do not bend it; the command the device reports it applied,
``/lff/master/applied_command``, when recorded); when recorded, the received F_e of
``/lff/master/state`` for the contact check and the recorder's parameter snapshot
``/lff/recorder/parameters`` (the command bound ``limits.force`` and the F/T saturation ``ft.saturation``
for the saturation check, and, in sim, the device the sim ran, reported for comparison).
Fits with :func:`lff_bringup.tuning.identify.identify` and writes to ``DIR`` (default ``identify``):

- ``identify.json``: estimates with 95 % intervals, fit quality, validation on held-out segments, the
  segments used and dropped (with reasons), per-bag sources;
- ``identify.yaml``: ``passivity.model_mass``/``model_damping`` (eq. 9) and the sim's ``device.*`` and
  ``sensor.bias``, in ``ros__parameters`` form, for ``lff-bringup --config`` or ``lff-param load``;
- ``identify.png``: the force equation fitted and the validation traces.

Exit status 0, or 2 with a message naming what is missing when a bag cannot identify the model (not a
bag, a missing topic or field, too short, no motion, non-finite data). ``--ros-args -r FROM:=TO`` remaps
topic names (hardware bags); other ROS arguments are accepted and ignored.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from lff_bringup.bag import BagError, BagReader
from lff_bringup.bag.analyze import _dof, _recorded_parameters, _stamp_ns, _twist, _wrench
from lff_bringup.config import ConfigError, load_config_file, resolve_graph, to_ros_yaml

from .identify import (
    DeviceRecording,
    IdentificationError,
    IdentificationResult,
    IdentifyOptions,
    config_overrides,
    identify,
)

__all__ = ["REQUIRED", "TOPICS", "BadBag", "load_recording", "main", "split_ros_args"]

TOPICS = {
    "ft_wrench": "/lff/master/ft_wrench",
    "device_twist": "/lff/master/device_twist",
    "force_command": "/lff/master/force_command",
    "applied_command": "/lff/master/applied_command",
    "master_state": "/lff/master/state",
    "operator_target": "/lff/operator/target",
    "parameters": "/lff/recorder/parameters",
}
REQUIRED = {
    "ft_wrench": "geometry_msgs/WrenchStamped: the handle F/T, stamped by the device",
    "device_twist": "geometry_msgs/Twist or TwistStamped: the device velocity",
    "force_command": "geometry_msgs/WrenchStamped, Wrench or std_msgs/Float64MultiArray: the force command the device applies",
}


class BadBag(IdentificationError):
    """A bag cannot be read for identification: not a bag, or a topic or field is missing."""


def split_ros_args(argv: Sequence[str]) -> tuple[list[str], dict[str, str], list[str]]:
    """(own arguments, topic remaps from ``-r/--remap FROM:=TO``, other ROS arguments) of ``argv``."""
    argv = list(argv)
    if "--ros-args" not in argv:
        return argv, {}, []
    i = argv.index("--ros-args")
    own, ros = argv[:i], argv[i + 1:]
    if "--" in ros:
        j = ros.index("--")
        own += ros[j + 1:]
        ros = ros[:j]
    remaps: dict[str, str] = {}
    rest: list[str] = []
    k = 0
    while k < len(ros):
        if ros[k] in ("-r", "--remap") and k + 1 < len(ros) and ":=" in ros[k + 1]:
            src, dst = ros[k + 1].split(":=", 1)
            remaps[src] = dst
            k += 2
        else:
            rest.append(ros[k])
            k += 1
    return own, remaps, rest


def _field(col: np.ndarray | None, what: str, bag: Any, topic: str, cols: Mapping[str, np.ndarray]) -> np.ndarray:
    if col is None:
        raise BadBag(f"{bag}: {topic} is not {what} (fields: {', '.join(sorted(cols))})")
    return np.asarray(col, dtype=np.float64)


def load_recording(bag: str | Path, *, topics: Mapping[str, str] = TOPICS, dof: int = 0,
                   label: str | None = None) -> tuple[DeviceRecording, dict[str, Any]]:
    """One bag as a :class:`DeviceRecording` of axis ``dof`` on the device's own timeline, and what was read.

    Device tick j: its F/T stamp t_j, the F/T sample F_j and the velocity V_j (the twist it published in
    the same tick, matched by log time). Step j runs from V_j to V_{j+1} under the command the device
    applied at tick j + 1 (``/lff/master/applied_command`` of the same stamp when recorded; else the newest
    ``/lff/master/force_command`` by publish time, which misses the commands the device received only after
    its tick, and none yet or older than the sim's ``command_timeout_s`` drops the step), and its
    interaction force is F_{j+1}. Time: in sim, the
    operator target's ``trajectory_time`` of the same tick (the sim integrates one fixed step per timer
    period that passed, so its clock is exact where wall stamps of a loaded machine are not; ticks before
    the trajectory are dropped), else the F/T stamps. F_e for the contact check: the master's received F_e
    (``/lff/master/state``) when recorded."""
    name = label or Path(bag).resolve().name
    try:
        reader = BagReader(bag)
    except (BagError, OSError, ValueError) as exc:
        raise BadBag(f"{bag}: not a readable bag: {exc}") from exc
    present = {t for t, info in reader.topics.items() if int(info["count"]) > 0}
    missing = [f"{topics[r]} ({what})" for r, what in REQUIRED.items() if topics[r] not in present]
    if missing:
        raise BadBag(f"{bag}: missing or empty topic(s) {'; '.join(missing)}; topics in the bag: "
                     f"{', '.join(sorted(present)) or 'none'} (other names: --ros-args -r /lff/...:=/yours)")
    try:
        ft, tw, fc = (reader.arrays(topics[r]) for r in REQUIRED)
    except (BagError, KeyError, ValueError) as exc:
        raise BadBag(f"{bag}: a required topic cannot be decoded: {exc}") from exc
    # the driver types (issue 14) as well as lff's defaults (the F/T must be stamped: checked below)
    f = _field(_wrench(ft, dof), "a wrench", bag, topics["ft_wrench"], ft)
    v_tw = _field(_twist(tw, dof), "a Twist or TwistStamped", bag, topics["device_twist"], tw)
    u_fc = _field(_wrench(fc, dof), "a WrenchStamped, Wrench or Float64MultiArray", bag, topics["force_command"], fc)
    ns = _stamp_ns(ft)
    if ns is None:
        raise BadBag(f"{bag}: {topics['ft_wrench']} messages carry no header stamps (identification puts the "
                     f"samples on the device's own timeline: record the F/T as geometry_msgs/WrenchStamped)")
    ft_log = np.asarray(ft["log_time"], dtype=np.int64)
    order = np.argsort(ns, kind="stable")
    ns, f, ft_log = ns[order], f[order], ft_log[order]
    # the twist of the same device tick: nearest by log time (published right after the F/T)
    tw_log = np.asarray(tw["log_time"], dtype=np.int64)
    o = np.argsort(tw_log, kind="stable")
    tw_log, v_tw = tw_log[o], v_tw[o]
    i = np.clip(np.searchsorted(tw_log, ft_log), 1, max(tw_log.size - 1, 1))
    near = np.where(np.abs(tw_log[i - 1] - ft_log) <= np.abs(tw_log[np.minimum(i, tw_log.size - 1)] - ft_log), i - 1, i)
    near = np.minimum(near, tw_log.size - 1)
    v = np.where(np.abs(tw_log[near] - ft_log) <= 1_000_000, v_tw[near], np.nan)
    # the command held at the next device tick
    fc_log = np.asarray(fc["log_time"], dtype=np.int64)
    o = np.argsort(fc_log, kind="stable")
    fc_log, u_fc = fc_log[o], u_fc[o]
    values, node_names = _recorded_parameters(reader, topics["parameters"])
    mc, dv = values.get("master_controller", {}), values.get("master_device_sim", {})
    timeout_ns = int(float(dv.get("command_timeout_s", 0.05)) * 1e9)
    j = np.searchsorted(fc_log, ft_log[1:], side="right") - 1
    has = j >= 0
    jj = np.maximum(j, 0)
    u = np.where(has, u_fc[jj], 0.0)
    stale = ~has | (ft_log[1:] - fc_log[jj] > timeout_ns)
    command_source = f"{topics['force_command']}: the newest by log time at the next device tick"
    excluded = {"no fresh force command": stale}
    ap_topic = topics["applied_command"]
    if ap_topic in present:  # what the device applied, stamped as its F/T sample: exact pairing
        ap = reader.arrays(ap_topic)
        ap_ns = _stamp_ns(ap)
        ap_u = _wrench(ap, dof)
        if ap_ns is not None and ap_u is not None:
            o = np.argsort(ap_ns, kind="stable")
            ap_ns, ap_u = ap_ns[o], np.asarray(ap_u, dtype=np.float64)[o]
            k = np.clip(np.searchsorted(ap_ns, ns[1:]), 0, ap_ns.size - 1)
            u = np.where(ap_ns[k] == ns[1:], ap_u[k], np.nan)
            excluded = {}
            command_source = f"{ap_topic} (the command the device applied, same stamp as the F/T)"
    t = (ns - ns[0]).astype(np.float64) * 1e-9
    time_base = f"{topics['ft_wrench']} header stamps"
    tg_topic = topics["operator_target"]
    if tg_topic in present:  # sim: the device's own clock (ticks x dt), exact whatever the scheduling
        tg = reader.arrays(tg_topic)
        tg_ns, tt = _stamp_ns(tg), tg.get("trajectory_time")
        if tg_ns is not None and tt is not None:
            o = np.argsort(tg_ns, kind="stable")
            tg_ns, tt = tg_ns[o], np.asarray(tt, dtype=np.float64)[o]
            k = np.clip(np.searchsorted(tg_ns, ns), 0, tg_ns.size - 1)
            same = tg_ns[k] == ns
            if np.mean(same) > 0.99:
                t_sim = np.where(same & (tt[k] >= 0.0), tt[k], np.nan)
                excluded["no sim clock (before the trajectory)"] = ~np.isfinite(t_sim[:-1]) | ~np.isfinite(t_sim[1:])
                t = np.where(np.isfinite(t_sim), t_sim, t - t[-1] - 1.0)  # unclocked ticks first, then dropped
                time_base = f"{tg_topic} trajectory_time (the sim's ticks x dt)"
    f_e = None
    ms_topic = topics["master_state"]
    if ms_topic in present:
        ms = reader.arrays(ms_topic)
        ms_ns, fe = _stamp_ns(ms), _dof(ms.get("f_e"), dof)
        if ms_ns is not None and fe is not None:
            o = np.argsort(ms_ns, kind="stable")
            f_e = np.interp(ns[:-1], ms_ns[o], fe[o], left=np.nan, right=np.nan)
            f_e = np.where(np.isfinite(f_e), f_e, 0.0)  # outside the master's span: no contact known
    u_limit = float(mc.get("limits.force", math.inf))
    f_limit = float(mc.get("ft.saturation", math.inf))
    rec = DeviceRecording(t[:-1], v[:-1], v[1:], u, f[1:], f_e, name, u_limit, f_limit, excluded)
    sim = {k: dv[k] for k in ("device.mass", "device.damping", "device.coulomb", "device.coulomb_v_smooth",
                              "sensor.bias", "sensor.noise_std") if k in dv}
    meta = {"bag": str(bag), "label": name, "topics": {r: topics[r] for r in REQUIRED}, "time_base": time_base,
            "command_source": command_source,
            "contact_from": f"{ms_topic}:f_e" if f_e is not None else "not recorded (no contact check)",
            "device_ticks": int(t.size), "duration_s": float(t[-1]) if t.size else 0.0,
            "twist_matched_fraction": float(np.mean(np.isfinite(v))) if v.size else 0.0,
            "limits_force_N": u_limit, "ft_saturation_N": f_limit,
            "parameters_recorded": sorted(node_names.values()), "recorded_device_sim": sim}
    return rec, meta


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        f = float(obj)
        return f if math.isfinite(f) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def write_outputs(result: IdentificationResult, bags: Sequence[Mapping[str, Any]], out: Path,
                  plot: bool = True) -> dict[str, Path]:
    """identify.json, identify.yaml (checked through the graph config loader) and identify.png."""
    out.mkdir(parents=True, exist_ok=True)
    overrides = config_overrides(result)
    yaml_path = out / "identify.yaml"
    yaml_path.write_text("# lff-identify: the identified device (eq. 6) for lff-bringup --config / lff-param load\n"
                         + to_ros_yaml(overrides))
    try:
        resolve_graph(load_config_file(yaml_path))
    except ConfigError as exc:  # a value outside a parameter's range: say so, keep the JSON
        result.warnings.append(f"identify.yaml does not load: {exc}")
    doc = {"bags": list(bags), **result.to_dict(), "config": overrides}
    json_path = out / "identify.json"
    json_path.write_text(json.dumps(_jsonable(doc), indent=2))
    paths = {"json": json_path, "yaml": yaml_path}
    if plot:
        try:
            from . import plots
        except ImportError:  # matplotlib missing: the figure is optional
            return paths
        paths["png"] = plots.plot_identification(result, out / "identify.png")
    return paths


def main(argv: Sequence[str] | None = None) -> int:
    own, remaps, _ros_rest = split_ros_args(sys.argv[1:] if argv is None else argv)
    d = IdentifyOptions()
    ap = argparse.ArgumentParser(prog="lff-identify", description=__doc__.split("\n\n")[0],
                                 epilog="Arguments after --ros-args: -r FROM:=TO remaps a topic name; others are ignored.")
    ap.add_argument("bags", nargs="+", type=Path, metavar="BAG", help="bag directories (or .mcap files)")
    ap.add_argument("--out", type=Path, default=Path("identify"), help="output directory (default ./identify)")
    ap.add_argument("--dof", type=int, default=0, help="axis to identify (0: x)")
    ap.add_argument("--cutoff-hz", type=float, default=d.cutoff_hz, help=f"zero-phase low-pass cutoff [Hz] (default {d.cutoff_hz:g})")
    ap.add_argument("--segment-s", type=float, default=d.segment_s, help=f"segment length [s] (default {d.segment_s:g})")
    ap.add_argument("--v-min", type=float, default=d.v_min_m_s, help=f"RMS velocity below which a segment has no motion [m/s] (default {d.v_min_m_s:g})")
    ap.add_argument("--contact-threshold", type=float, default=d.contact_threshold_N, help=f"|F_e| above this is contact [N] (default {d.contact_threshold_N:g})")
    ap.add_argument("--holdout-every", type=int, default=d.holdout_every, help=f"every n-th usable segment is held out for validation (0: none; default {d.holdout_every})")
    ap.add_argument("--v-smooth", type=float, default=None, help="fixed Coulomb tanh smoothing velocity [m/s] (default: fitted)")
    ap.add_argument("--no-plot", action="store_true", help="skip identify.png")
    args = ap.parse_args(own)
    topics = {role: remaps.get(t, t) for role, t in TOPICS.items()}
    try:
        opts = IdentifyOptions(cutoff_hz=args.cutoff_hz, segment_s=args.segment_s,
                               min_segment_s=min(d.min_segment_s, args.segment_s), v_min_m_s=args.v_min,
                               contact_threshold_N=args.contact_threshold, holdout_every=args.holdout_every,
                               v_smooth_m_s=args.v_smooth)
        recs, metas = [], []
        for bag in args.bags:
            rec, meta = load_recording(bag, topics=topics, dof=args.dof)
            recs.append(rec)
            metas.append(meta)
        result = identify(recs, opts)
    except IdentificationError as exc:
        print(f"lff-identify: {exc}", file=sys.stderr)
        return 2
    paths = write_outputs(result, metas, args.out, plot=not args.no_plot)
    conf = round(100 * opts.confidence)
    for e in result.estimates.values():
        print(f"{e.name:<14s} {e.value:10.4f} {e.unit:<6s} {conf} % CI [{e.ci_low:.4f}, {e.ci_high:.4f}]")
    q, v = result.quality, result.validation
    n_fit = sum(s.use == "fit" for s in result.segments)
    n_val = sum(s.use == "validation" for s in result.segments)
    n_drop = sum(s.use == "dropped" for s in result.segments)
    print(f"coulomb v_s {result.v_smooth_m_s:.4g} m/s ({'fitted' if result.v_smooth_fitted else 'fixed'}); "
          f"R^2 {q['r_squared']:.5f}, residual {q['residual_rms_N']:.3f} N RMS; segments: {n_fit} fit, {n_val} held out, "
          f"{n_drop} dropped; validation fit {v['fit_percent']:.1f} %, {v['rmse_m_s'] * 1e3:.2f} mm/s RMS")
    dropped = result.to_dict()["segments"]["dropped"]
    if dropped:
        print("dropped: " + ", ".join(f"{k} {v}" for k, v in sorted(dropped.items())))
    for w in result.warnings:
        print(f"warning: {w}", file=sys.stderr)
    print(f"-> {', '.join(str(p) for p in paths.values())}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
