"""``lff-experiment``: the deterministic offline reproduction of the paper's experiments (Sec. 2.2, 5).

Runs every case of ``config/experiment.yaml`` (overrides of the graph configuration ``config/lff.yaml``)
in lockstep at 1 kHz with the same core the nodes use, and writes ``results.json`` (one object per
case), ``<case>.csv`` time series, PNG figures per case (like Figs. 4-14) and ``fig15.png`` (the
normalized RMSE bars), then checks the paper's claims (``claims.json``).

``--sweep node.param=v1,v2,...`` (repeatable) runs the grid of all combinations for the selected cases
and writes ``sweep.json`` / ``sweep.csv`` with the throughput in runs per minute.
"""

from __future__ import annotations

import argparse
import csv
import itertools
import json
import math
import os
import sys
import time
from collections.abc import Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..config import DEFAULT_CONFIG, REPO_CONFIG, ConfigError, apply_sets, load_config_file, resolve_graph
from .lockstep import SimResult, run_lockstep

__all__ = ["ExperimentError", "load_cases", "case_values", "check_claims", "run_cases", "main"]

DEFAULT_CASES = REPO_CONFIG / "experiment.yaml"
CSV_COLUMNS = ("t", "x_d", "x_m", "x_s", "f_h", "f_e", "alpha", "gamma", "beta", "f_m", "force_command", "p_obs", "phase_contact")


class ExperimentError(RuntimeError):
    """A case or sweep specification is invalid."""


def load_cases(path: str | Path = DEFAULT_CASES) -> dict[str, dict[str, Any]]:
    p = Path(path)
    if not p.is_file():
        raise ExperimentError(f"cases file {p} does not exist")
    doc = yaml.safe_load(p.read_text()) or {}
    cases = doc.get("cases")
    if not isinstance(cases, Mapping) or not cases:
        raise ExperimentError(f"{p}: no 'cases' map")
    return {str(k): dict(v or {}) for k, v in cases.items()}


def case_values(
    base: Mapping[str, Mapping[str, Any]], case: Mapping[str, Any], sets: Sequence[str] = ()
) -> dict[str, dict[str, Any]]:
    """Resolved {node: values} of one case: base config, then the case's overrides, then ``--set``."""
    merged: dict[str, dict[str, Any]] = {k: dict(v) for k, v in base.items()}
    for node, over in case.items():
        if node == "description":
            continue
        if not isinstance(over, Mapping):
            raise ExperimentError(f"case entry {node!r} must be a map of parameters")
        merged.setdefault(node, {}).update(over)
    merged = apply_sets(merged, sets)
    return resolve_graph(merged)


def _run_one(args: tuple[str, dict[str, dict[str, Any]]]) -> tuple[str, SimResult, float]:
    name, values = args
    t0 = time.perf_counter()
    result = run_lockstep(values)
    return name, result, time.perf_counter() - t0


def run_cases(
    jobs: Sequence[tuple[str, dict[str, dict[str, Any]]]], workers: int = 1, progress: bool = True
) -> list[tuple[str, SimResult, float]]:
    """Run (name, values) jobs, in parallel processes when ``workers`` > 1; results in job order."""
    out: list[tuple[str, SimResult, float]] = []
    total = len(jobs)
    t_start = time.perf_counter()

    def report(done: int, name: str) -> None:
        if progress:
            el = time.perf_counter() - t_start
            eta = el / done * (total - done) if done else float("nan")
            print(f"\r[{done}/{total}] {name:<32s} {el:6.1f} s elapsed, ~{eta:5.1f} s left", end="", file=sys.stderr, flush=True)

    if workers <= 1 or total <= 1:
        for i, job in enumerate(jobs):
            report(i, job[0])
            out.append(_run_one(job))
        report(total, "done")
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            for i, res in enumerate(pool.map(_run_one, jobs)):
                out.append(res)
                report(i + 1, res[0])
    if progress:
        print(file=sys.stderr)
    return out


def _write_csv(path: Path, series: Mapping[str, np.ndarray]) -> None:
    cols = [c for c in CSV_COLUMNS if c in series]
    data = np.column_stack([series[c] for c in cols])
    np.savetxt(path, data, delimiter=",", header=",".join(cols), comments="", fmt="%.6g")


def check_claims(results: Mapping[str, Mapping[str, Any]]) -> list[dict[str, Any]]:
    """The reproduction claims of issue 2 / paper Sec. 2.2 and 5, each with its numbers and verdict."""
    claims: list[dict[str, Any]] = []

    def add(name: str, ok: bool, detail: str) -> None:
        claims.append({"claim": name, "holds": bool(ok), "detail": detail})

    r = results
    if "fig4_const_nodelay" in r:
        c = r["fig4_const_nodelay"]
        add("fig4 transparent and stable", c["stable"] and c["nrmse_free"] <= 0.25 and c["nrmse_contact"] <= 0.25,
            f"nRMSE free {c['nrmse_free']:.3f}, contact {c['nrmse_contact']:.3f} (<= 0.25), stable {c['stable']}")
    if "fig5_const_delay" in r:
        c = r["fig5_const_delay"]
        add("fig5 unstable", not c["stable"], f"stable {c['stable']}, HF coupling force {c['hf_coupling_force_rms_N']:.2f} N, onsets {c['contact_onsets']}")
    if "fig12_varying_unpassivated" in r:
        c = r["fig12_varying_unpassivated"]
        add("fig12 violates passivity", c["passivity_violation_J"] > 1e-6, f"violation {c['passivity_violation_J']:.3g} J")
    for name in ("fig13_model_based", "fig14_tdpa"):
        if name not in r:
            continue
        c = r[name]
        add(f"{name} stable and passive", c["stable"] and c["passivity_violation_J"] <= 1e-6,
            f"stable {c['stable']}, violation {c['passivity_violation_J']:.3g} J (<= 1e-6)")
        if "fig6_noff" in r and "fig7_const" in r:
            for phase in ("free", "contact"):
                key = f"nrmse_{phase}"
                a, b = r["fig6_noff"][key], r["fig7_const"][key]
                better, worse = min(a, b), max(a, b)
                v = c[key]
                add(f"{name} {phase}: <= 1.1x better and <= 0.5x worse of fig6/fig7",
                    v <= 1.1 * better and v <= 0.5 * worse,
                    f"{v:.3f} vs fig6 {a:.3f}, fig7 {b:.3f}: limits {1.1 * better:.3f} and {0.5 * worse:.3f}")
    return claims


def _parse_sweep(items: Sequence[str]) -> list[tuple[str, list[str]]]:
    axes = []
    for item in items:
        if "=" not in item:
            raise ExperimentError(f"--sweep expects node.param=v1,v2,..., got {item!r}")
        key, vals = item.split("=", 1)
        values = [v for v in vals.split(",") if v != ""]
        if not values:
            raise ExperimentError(f"--sweep {item!r}: no values")
        axes.append((key, values))
    return axes


def _plots():
    try:
        from . import plots
    except ImportError:  # matplotlib missing: figures are optional, results are not
        return None
    return plots


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="lff-experiment", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, type=Path, help="output directory")
    ap.add_argument("--cases", default="", help="comma-separated case names (default: all)")
    ap.add_argument("--config", type=Path, default=None, help=f"graph config YAML (default {DEFAULT_CONFIG.name} if present)")
    ap.add_argument("--cases-file", type=Path, default=DEFAULT_CASES, help="cases YAML")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="NODE.PARAM=VALUE", help="override for every case")
    ap.add_argument("--sweep", action="append", default=[], metavar="NODE.PARAM=V1,V2,...", help="parameter grid axis (repeatable)")
    ap.add_argument("--jobs", type=int, default=max(1, min(2, os.cpu_count() or 1)), help="parallel worker processes")
    ap.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    ap.add_argument("--quiet", action="store_true", help="no progress line")
    args = ap.parse_args(argv)

    try:
        config_path = args.config or (DEFAULT_CONFIG if DEFAULT_CONFIG.is_file() else None)
        base = load_config_file(config_path) if config_path else {}
        cases = load_cases(args.cases_file)
        names = [n for n in args.cases.split(",") if n] or list(cases)
        unknown = [n for n in names if n not in cases]
        if unknown:
            raise ExperimentError(f"unknown case(s) {', '.join(unknown)}; known: {', '.join(cases)}")
        sweep_axes = _parse_sweep(args.sweep)
        jobs: list[tuple[str, dict[str, dict[str, Any]]]] = []
        if sweep_axes:
            for name in names:
                for combo in itertools.product(*[vals for _, vals in sweep_axes]):
                    sets = list(args.sets) + [f"{k}={v}" for (k, _), v in zip(sweep_axes, combo)]
                    label = name + "[" + ",".join(f"{k}={v}" for (k, _), v in zip(sweep_axes, combo)) + "]"
                    jobs.append((label, case_values(base, cases[name], sets)))
        else:
            jobs = [(name, case_values(base, cases[name], args.sets)) for name in names]
    except (ConfigError, ExperimentError) as exc:
        print(f"lff-experiment: {exc}", file=sys.stderr)
        return 2

    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    runs = run_cases(jobs, workers=args.jobs, progress=not args.quiet)
    wall = time.perf_counter() - t0
    sim_s = sum(float(r.series["t"][-1] + (r.series["t"][1] - r.series["t"][0])) for _, r, _ in runs if r.series["t"].size > 1)

    if sweep_axes:
        rows = []
        for label, result, el in runs:
            row = {"run": label, "wall_s": el, **result.metrics}
            rows.append(row)
        (out / "sweep.json").write_text(json.dumps({"runs": rows, "runs_per_minute": 60.0 * len(runs) / wall,
                                                    "workers": args.jobs, "wall_s": wall}, indent=2))
        with open(out / "sweep.csv", "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
        print(f"{len(runs)} runs in {wall:.1f} s: {60.0 * len(runs) / wall:.1f} runs/min, "
              f"{sim_s / wall:.0f}x real time aggregate ({args.jobs} workers) -> {out / 'sweep.json'}")
        return 0

    results = []
    by_name: dict[str, dict[str, Any]] = {}
    plots = None if args.no_plots else _plots()
    for (name, result, el), case_name in zip(runs, names):
        entry = {"case": name, "description": cases[case_name].get("description", ""), **result.metrics,
                 "wall_s": el, "real_time_factor": float(result.series["t"][-1]) / el if el > 0 else math.inf}
        results.append(entry)
        by_name[name] = entry
        _write_csv(out / f"{name}.csv", result.series)
        if plots is not None:
            wall_pos = float(result.values["slave"]["wall.position"]) if result.values["slave"]["wall.enabled"] else None
            plots.plot_run(result.series, f"{name}: {entry['description']}", out / f"{name}.png", wall_position=wall_pos)
    if plots is not None:
        plots.plot_fig15(results, out / "fig15.png")
    claims = check_claims(by_name)
    (out / "results.json").write_text(json.dumps(results, indent=2))
    (out / "claims.json").write_text(json.dumps(claims, indent=2))

    print(f"{'case':<28s} {'nRMSE free':>10s} {'nRMSE cont':>10s} {'peak F_e':>9s} {'stable':>7s} {'viol [J]':>9s} {'PC act':>7s}")
    for e in results:
        print(f"{e['case']:<28s} {e['nrmse_free']:10.3f} {e['nrmse_contact']:10.3f} {e['peak_fe_N']:9.1f} "
              f"{str(e['stable']):>7s} {e['passivity_violation_J']:9.2e} {e['pc_active_fraction']:7.2f}")
    for c in claims:
        print(f"[{'ok' if c['holds'] else 'FAIL'}] {c['claim']}: {c['detail']}")
    print(f"{len(runs)} cases, {sim_s:.1f} simulated s in {wall:.1f} s wall ({sim_s / wall:.1f}x real time, {args.jobs} workers) -> {out}")
    return 0 if all(c["holds"] for c in claims) else 1


if __name__ == "__main__":
    sys.exit(main())
