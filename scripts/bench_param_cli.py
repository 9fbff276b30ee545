"""Time typical ``lff-param get``/``set``/``dump`` calls against a running node.

Usage: scripts/venv_exec.sh python scripts/bench_param_cli.py [--runs N] [--src DIR ...]

Starts ``test/param_target_node.py`` on its own ROS_DOMAIN_ID, then runs
``python -m lff_bringup.params.cli`` (a fresh process each time, as a user
would) ``--runs`` times per verb for every ``--src`` tree (PYTHONPATH),
interleaved so that all trees see the same machine load.  Prints the
median, min and max wall time per verb and tree, in seconds, and the median
of the runs without a late discovery (see ``SLOW_S``).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SLOW_S = 1.5
"""A run over this took a late DDS discovery (the wait for the services is bimodal here:
~0.01-0.05 s or ~2-2.6 s, before and after the AsyncParameterClient swap alike)."""


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=7)
    ap.add_argument("--src", action="append", help="source tree(s) to time (default: this tree's src)")
    ns = ap.parse_args()
    srcs = ns.src or [str(ROOT / "src")]
    env = dict(os.environ)
    env.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 101))
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    node, nsp = f"bench_{os.getpid()}", "/lff_param_bench"
    full = f"{nsp}/{node}"
    target = subprocess.Popen([sys.executable, str(ROOT / "test" / "param_target_node.py"), node, nsp],
                              env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert target.stdout is not None
        for line in target.stdout:
            if line.startswith("READY"):
                break
        else:
            print("target did not start", file=sys.stderr)
            return 1
        verbs = {
            "get": ["get", full, "gain.k_p"],
            "set": ["set", full, "gain.k_p", "2"],
            "dump": ["dump", full],
        }
        times = {(s, v): [] for s in srcs for v in verbs}
        for _ in range(ns.runs):
            for verb, args in verbs.items():
                for src in srcs:
                    e = dict(env, PYTHONPATH=src)
                    t0 = time.perf_counter()
                    res = subprocess.run([sys.executable, "-m", "lff_bringup.params.cli", "--timeout", "10", *args],
                                         env=e, capture_output=True, text=True, timeout=60)
                    dt = time.perf_counter() - t0
                    if res.returncode != 0:
                        print(f"{verb} failed ({src}): {res.stderr}", file=sys.stderr)
                        return 1
                    times[(src, verb)].append(dt)
        for (src, verb), ts in times.items():
            fast = [t for t in ts if t < SLOW_S]
            fast_med = f"{statistics.median(fast):.3f}" if fast else "-"
            print(f"{verb:5s} median {statistics.median(ts):.3f} s  min {min(ts):.3f}  max {max(ts):.3f}"
                  f"  fast-run median {fast_med}  slow runs {len(ts) - len(fast)}/{len(ts)}  {src}")
    finally:
        target.terminate()
        target.wait(timeout=10)
    return 0


if __name__ == "__main__":
    sys.exit(main())
