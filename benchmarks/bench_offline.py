#!/usr/bin/env python3
"""Offline lockstep simulation speed: simulated seconds per wall second (1-DoF and 6-DoF) of the compiled
engine (percentiles over repeated runs, the first call's cache load apart) and of the objects engine (the
core objects' methods per tick, what the nodes run), and the sweep throughput in runs per minute.

Run: .venv/bin/python benchmarks/bench_offline.py [--duration 10] [--repeats 7] [--sweep-runs 8]
(also part of `make bench`). Each run includes building the objects and computing the metrics.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from lff_bringup.config import resolve_graph
from lff_bringup.offline.experiment import case_values, load_cases, run_cases
from lff_bringup.offline.lockstep import run_lockstep

TARGET_1DOF = 200.0


def speed(n_dof: int, duration_s: float, repeats: int, engine: str = "compiled") -> tuple[float, list[float]]:
    """(first run's real-time factor, the factors of ``repeats`` further runs)."""
    values = resolve_graph({n: {"n_dof": n_dof} for n in ("master_controller", "master_device_sim", "slave")})
    factors = []
    for _ in range(repeats + 1):
        t0 = time.perf_counter()
        run_lockstep(values, duration_s=duration_s, engine=engine)
        factors.append(duration_s / (time.perf_counter() - t0))
    return factors[0], factors[1:]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=10.0, help="simulated seconds per run")
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--sweep-runs", type=int, default=8, help="runs of the sweep throughput part (0: skip it)")
    ap.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1))
    args = ap.parse_args()
    print(f"offline lockstep, {args.duration:.0f} simulated s per run, {args.repeats} runs (machine: {os.cpu_count()} cores)")
    for n in (1, 6):
        first, factors = speed(n, args.duration, args.repeats)
        p10, med, p90 = np.percentile(factors, [10, 50, 90])
        _, ref = speed(n, min(args.duration, 5.0), 1, engine="objects")
        extra = f"  ratio to the {TARGET_1DOF:.0f}x target: {med / TARGET_1DOF:.2f}" if n == 1 else ""
        print(f"  {n}-DoF compiled: {med:7.1f}x real time (p10 {p10:.1f}x, p90 {p90:.1f}x; first call {first:.1f}x), "
              f"{1e3 / med:5.2f} us per 1 ms tick{extra}")
        print(f"  {n}-DoF objects:  {ref[0]:7.1f}x real time, {1e3 / ref[0]:5.1f} us per tick "
              f"(compiled/objects: {med / ref[0]:.1f})")
    if args.sweep_runs <= 0:
        return 0
    cases = load_cases()
    alphas = np.linspace(0.2, 2.0, args.sweep_runs)
    jobs = [(f"alpha_max={a:.2f}", case_values({}, cases["fig14_tdpa"], [f"master_controller.gain.alpha_max={a:.4f}"])) for a in alphas]
    t0 = time.perf_counter()
    runs = run_cases(jobs, workers=args.jobs, progress=False)
    wall = time.perf_counter() - t0
    sim = sum(float(r.series["t"][-1]) for _, r, _ in runs)
    print(f"  sweep: {len(runs)} full paper-trajectory runs ({sim / len(runs):.1f} s each) in {wall:.1f} s with {args.jobs} workers: "
          f"{60.0 * len(runs) / wall:.1f} runs/min, {sim / wall:.1f}x real time aggregate")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
