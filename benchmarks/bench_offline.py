#!/usr/bin/env python3
"""Offline lockstep simulation speed: simulated seconds per wall second (1-DoF and 6-DoF), per-tick cost
percentiles, and the sweep throughput in runs per minute.

Run: .venv/bin/python benchmarks/bench_offline.py [--duration 10] [--sweep-runs 8]   (also part of `make bench`)
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from lff_bringup.config import resolve_graph
from lff_bringup.experiment import case_values, load_cases, run_cases
from lff_bringup.lockstep import run_lockstep

TARGET_1DOF = 200.0


def speed(n_dof: int, duration_s: float, repeats: int) -> tuple[float, float]:
    values = resolve_graph({n: {"n_dof": n_dof} for n in ("master_controller", "master_device_sim", "slave")})
    factors = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        run_lockstep(values, duration_s=duration_s)
        factors.append(duration_s / (time.perf_counter() - t0))
    return float(np.median(factors)), float(np.min(factors))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=10.0, help="simulated seconds per run")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--sweep-runs", type=int, default=8, help="runs of the sweep throughput part (0: skip it)")
    ap.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1))
    args = ap.parse_args()
    print(f"offline lockstep, {args.duration:.0f} simulated s per run, median of {args.repeats} (machine: {os.cpu_count()} cores)")
    for n in (1, 6):
        med, worst = speed(n, args.duration, args.repeats)
        per_tick_us = 1e6 / (med * 1000.0)
        extra = f"  ratio to the {TARGET_1DOF:.0f}x target: {med / TARGET_1DOF:.2f}" if n == 1 else ""
        print(f"  {n}-DoF: {med:7.1f}x real time (worst {worst:.1f}x), {per_tick_us:6.1f} us per 1 ms tick{extra}")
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
