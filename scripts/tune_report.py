#!/usr/bin/env python3
"""The numbers of docs/tuning.md: a tuned set (``lff-tune``'s tune.json) against the paper's (alpha_max 1.4,
k 1, F_e0 10 N) on the nominal device at the tuning delay and on device/delay settings the tuner did not see,
each run checked for the tuner's constraints (stable, passivity <= 1e-6 J on the gain port and the channel,
no command saturation, the slave following within 30 mm RMS and touching the wall on every push); plus a sweep of alpha_max around the tuned set (where a higher alpha_max pays off in
free motion and what it costs in contact).

    scripts/venv_exec.sh python scripts/tune_report.py TUNE_DIR [--out docs/tuning.json]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from lff_bringup.config import DEFAULT_CONFIG, load_config_file, resolve_graph
from lff_bringup.tuning.tune import PAPER_SET, Scenario, TuneProblem, run_scenario

# (label, device overrides, round-trip delay [s]); the first is the tuning setting
SETTINGS = [
    ("nominal 4 kg / 2 N s/m, 30 ms", {}, 0.03),
    ("heavy 7 kg / 4 N s/m / 3 N, 60 ms", {"device.mass": 7.0, "device.damping": 4.0, "device.coulomb": 3.0}, 0.06),
    ("light 2 kg / 0.8 N s/m / 1 N, 100 ms", {"device.mass": 2.0, "device.damping": 0.8, "device.coulomb": 1.0}, 0.1),
    ("nominal 4 kg / 2 N s/m, 80 ms", {}, 0.08),
]


def feasible(r: dict) -> bool:
    return (r["stable"] and r["violation_J"] <= 1e-6 and r["channel_violation_J"] <= 1e-6
            and r["peak_force_command_N"] < r["force_limit_N"] and r["tracking_rms_m"] <= 0.03
            and r["contact_episodes"] >= r["pushes"])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("tune_dir", type=Path)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    doc = json.loads((args.tune_dir / "tune.json").read_text())
    tuned = doc["chosen"]["params"]
    config = load_config_file(DEFAULT_CONFIG)
    rows = []
    print(f"tuned {tuned} (tuned at round-trip delays {doc['delays_s']} s, method {doc['method']})")
    print(f"{'setting':<40s} {'set':<6s} {'free':>7s} {'contact':>8s} {'sum':>7s} {'ok':>4s} {'viol [J]':>9s}  gain")
    for label, dev, delay in SETTINGS:
        over = {k: dict(v) for k, v in config.items()}
        over.setdefault("master_device_sim", {}).update(dev)
        problem = TuneProblem(resolve_graph(over), delays_s=(delay,))
        res = {name: run_scenario(problem, params, Scenario(delay)) for name, params in
               (("paper", PAPER_SET), ("tuned", tuned))}
        s = {k: r["nrmse_free"] + r["nrmse_contact"] for k, r in res.items()}
        gain = 1.0 - s["tuned"] / s["paper"]
        for name, r in res.items():
            print(f"{label:<40s} {name:<6s} {r['nrmse_free']:7.4f} {r['nrmse_contact']:8.4f} {s[name]:7.4f} "
                  f"{feasible(r)!s:>5s} {r['violation_J']:9.2e}" + (f"  {100 * gain:5.1f} %" if name == "tuned" else ""))
        rows.append({"setting": label, "device": dev, "delay_s": delay, "paper": res["paper"], "tuned": res["tuned"],
                     "improvement": gain})
    sweep = []
    over = {k: dict(v) for k, v in config.items()}
    problem = TuneProblem(resolve_graph(over), delays_s=(0.03,))
    print("alpha_max sweep at the tuned k, F_e0 (nominal, 30 ms):")
    for a in (0.0, 0.7, 1.4, 2.0, 2.5, 3.0, 3.5, 4.0, 5.0, 6.0):
        r = run_scenario(problem, {**tuned, "gain.alpha_max": a}, Scenario(0.03))
        sweep.append({"alpha_max": a, **r})
        print(f"  alpha_max {a:4.1f}: free {r['nrmse_free']:.4f} contact {r['nrmse_contact']:.4f} stable {r['stable']} "
              f"violation {r['violation_J']:.2e} J, PC active {100 * r['pc_active_fraction']:.0f} %, "
              f"peak |u| {r['peak_force_command_N']:.1f} N")
    if args.out:
        args.out.write_text(json.dumps({"tuned": tuned, "settings": rows, "alpha_sweep": sweep}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
