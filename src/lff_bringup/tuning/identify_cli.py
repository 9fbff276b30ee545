"""``lff-identify BAG [BAG ...] [--out DIR] [--ros-args -r /lff/master/state:=/other]``: the device model of
eq. 6 (M, B, Coulomb friction, F/T sensor bias) from recorded bags, sim or hardware.

Reads, per bag (:class:`lff_bringup.bag.BagReader`), the master controller's ``/lff/master/state``
(``lff_interfaces/MasterState``: per tick the handle force F_h it read, the device velocity V_m, the force
command it sent and the received F_e, all under one stamp) and, when recorded, the recorder's parameter
snapshot ``/lff/recorder/parameters`` (the command bound ``limits.force`` and the F/T saturation
``ft.saturation`` for the saturation check, and, in sim, the device the sim ran, reported for comparison).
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
from lff_bringup.bag.analyze import _dof, _recorded_parameters, _stamp_ns
from lff_bringup.config import ConfigError, load_config_file, resolve_graph, to_ros_yaml

from .identify import (
    DeviceRecording,
    IdentificationError,
    IdentificationResult,
    IdentifyOptions,
    config_overrides,
    identify,
)

__all__ = ["TOPICS", "BadBag", "load_recording", "main", "split_ros_args"]

TOPICS = {"master_state": "/lff/master/state", "parameters": "/lff/recorder/parameters"}
STATE_FIELDS = ("f_h", "velocity", "force_command", "f_e")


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


def load_recording(bag: str | Path, *, topics: Mapping[str, str] = TOPICS, dof: int = 0,
                   label: str | None = None) -> tuple[DeviceRecording, dict[str, Any]]:
    """One bag as a :class:`DeviceRecording` of axis ``dof`` and what was read (sources, recorded values)."""
    name = label or Path(bag).resolve().name
    try:
        reader = BagReader(bag)
    except (BagError, OSError, ValueError) as exc:
        raise BadBag(f"{bag}: not a readable bag: {exc}") from exc
    topic = topics["master_state"]
    info = reader.topics.get(topic)
    if info is None or int(info["count"]) == 0:
        present = ", ".join(sorted(reader.topics)) or "none"
        raise BadBag(f"{bag}: topic {topic} (lff_interfaces/MasterState: f_h, velocity, force_command, f_e) is "
                     f"{'empty' if info is not None else 'missing'}; topics in the bag: {present} "
                     f"(another name: --ros-args -r {TOPICS['master_state']}:=/yours)")
    try:
        cols = reader.arrays(topic)
    except (BagError, KeyError, ValueError) as exc:
        raise BadBag(f"{bag}: {topic} cannot be decoded: {exc}") from exc
    missing = [f for f in STATE_FIELDS if f not in cols]
    if missing:
        raise BadBag(f"{bag}: {topic} has no field(s) {', '.join(missing)} (is it lff_interfaces/MasterState?)")
    ns = _stamp_ns(cols)
    if ns is None:
        raise BadBag(f"{bag}: {topic} messages carry no header stamps")
    order = np.argsort(ns, kind="stable")
    t = (ns[order] - ns[order][0]).astype(np.float64) * 1e-9
    series = {}
    for f in STATE_FIELDS:
        col = _dof(cols[f], dof)
        assert col is not None
        series[f] = col[order]
    if np.all(np.isnan(series["f_h"])):
        raise BadBag(f"{bag}: {topic} has no axis {dof} (n_dof smaller than {dof + 1}?)")
    excluded: dict[str, np.ndarray] = {}
    if "state" in cols:
        state = np.asarray(cols["state"]).astype(str)[order]
        excluded["controller not active"] = state != "active"
    values, node_names = _recorded_parameters(reader, topics["parameters"])
    mc, dv = values.get("master_controller", {}), values.get("master_device_sim", {})
    u_limit = float(mc.get("limits.force", math.inf))
    f_limit = float(mc.get("ft.saturation", math.inf))
    rec = DeviceRecording.from_ticks(t, series["f_h"], series["velocity"], series["force_command"], f_e=series["f_e"],
                                     label=name, u_limit_N=u_limit, f_limit_N=f_limit, excluded=excluded)
    sim = {k: dv[k] for k in ("device.mass", "device.damping", "device.coulomb", "device.coulomb_v_smooth",
                              "sensor.bias", "sensor.noise_std") if k in dv}
    meta = {"bag": str(bag), "label": name, "topic": topic, "ticks": int(t.size), "duration_s": float(t[-1]),
            "limits_force_N": u_limit, "ft_saturation_N": f_limit,
            "parameters_recorded": sorted(node_names.values()), "recorded_device_sim": sim,
            "controller_active_fraction": float(np.mean(~excluded["controller not active"])) if excluded else None}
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
    for w in result.warnings:
        print(f"warning: {w}", file=sys.stderr)
    print(f"-> {', '.join(str(p) for p in paths.values())}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
