#!/usr/bin/env python3
"""lff-tune throughput: whole-trajectory lockstep candidate runs per minute (target >= 1500 on this machine's
cores) against the experiment sweep's (``lff-experiment --sweep``'s path, ``run_cases``) in the same run, and
the time to a result for the default budget (160 candidates x the scenarios of one delay and the device
+-20 %: 800 runs).

Run (it competes for CPU: under the live lock):
    flock /tmp/lff-live.lock scripts/venv_exec.sh python benchmarks/bench_tune.py [--jobs 2] [--budget 160]
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from lff_bringup.config import DEFAULT_CONFIG, load_config_file, resolve_graph
from lff_bringup.offline.experiment import case_values, load_cases, run_cases
from lff_bringup.offline.lockstep import run_lockstep
from lff_bringup.tuning.tune import TuneProblem, tune

TARGET_RUNS_PER_MIN = 1500.0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--budget", type=int, default=160, help="candidates of the time-to-result part (0: skip it)")
    ap.add_argument("--sweep-runs", type=int, default=24, help="runs of the sweep reference")
    ap.add_argument("--candidates", type=int, default=32, help="candidates of one throughput sample")
    ap.add_argument("--repeats", type=int, default=3, help="throughput samples (median printed)")
    ap.add_argument("--json", default=None, help="also write the numbers to this file")
    args = ap.parse_args()
    base = resolve_graph(load_config_file(DEFAULT_CONFIG))
    run_lockstep(base, duration_s=0.05)  # kernels loaded before the pools fork
    duration = run_lockstep(base, duration_s=None).series["t"][-1] + 1e-3
    print(f"lff-tune throughput, whole paper trajectory ({duration:.2f} s simulated per run), {args.jobs} jobs, "
          f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at start")

    cases = load_cases()
    jobs = [(f"alpha_max={a:.3f}", case_values({}, cases["fig14_tdpa"], [f"master_controller.gain.alpha_max={a:.4f}"]))
            for a in [0.2 + 1.8 * i / max(args.sweep_runs - 1, 1) for i in range(args.sweep_runs)]]
    sweep = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        run_cases(jobs, workers=args.jobs, progress=False)
        sweep.append(60.0 * len(jobs) / (time.perf_counter() - t0))
    sweep_rpm = float(np.median(sweep))
    print(f"  sweep (run_cases, {len(jobs)} runs) x{args.repeats}: median {sweep_rpm:6.0f} runs/min "
          f"({', '.join(f'{x:.0f}' for x in sweep)})")

    problem = TuneProblem(base, delays_s=(0.03,))
    rates = []
    for r in range(args.repeats):
        small = tune(problem, budget=args.candidates, seed=r, jobs=args.jobs, batch=8)
        rates.append(small.runs_per_minute)
    rpm = float(np.median(rates))
    print(f"  tuner ({args.candidates} candidates, {small.runs} runs) x{args.repeats}: median {rpm:6.0f} runs/min "
          f"({', '.join(f'{x:.0f}' for x in rates)}): x{rpm / sweep_rpm:.2f} the sweep, "
          f"x{rpm / TARGET_RUNS_PER_MIN:.2f} the {TARGET_RUNS_PER_MIN:.0f}/min target")
    out = {"jobs": args.jobs, "cores": os.cpu_count(), "sweep_runs_per_min": sweep, "tuner_runs_per_min": rates,
           "target_runs_per_min": TARGET_RUNS_PER_MIN}
    if args.budget > 0:
        full = tune(problem, budget=args.budget, seed=0, jobs=args.jobs, batch=8)
        d = full.to_dict()
        print(f"  time to result, default budget ({args.budget} candidates, {full.runs} runs): {full.wall_s:.1f} s "
              f"({full.runs_per_minute:.0f} runs/min); weighted nRMSE {full.chosen.score(problem.weights):.4f} vs the paper's "
              f"{full.reference.score(problem.weights):.4f} ({100 * d['improvement_over_paper']:.1f} % lower)"
              if full.chosen else f"  time to result: {full.wall_s:.1f} s, no feasible candidate")
        out.update(time_to_result_s=full.wall_s, budget=args.budget, budget_runs=full.runs,
                   budget_runs_per_min=full.runs_per_minute)
    print(f"  load average {os.getloadavg()[0]:.1f} at the end")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
