#!/usr/bin/env python3
"""Run every ``benchmarks/bench_*.py`` one after the other (``make bench``) and report which failed.

Each benchmark runs in its own interpreter (this venv's), with its output shown as it comes, so one that
crashes does not take the others down. ``python benchmarks/run_all.py [-k SUBSTRING] [-- ARGS...]``:
``-k`` selects benchmarks whose file name contains SUBSTRING; ARGS after ``--`` go to each benchmark.
Exit status: 0 when every selected benchmark exited 0.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    extra: list[str] = []
    if "--" in argv:
        i = argv.index("--")
        argv, extra = argv[:i], argv[i + 1 :]
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("-k", dest="select", default="", help="only benchmarks whose file name contains this")
    a = ap.parse_args(argv)
    benches = sorted(p for p in HERE.glob("bench_*.py") if a.select in p.name)
    if not benches:
        print(f"no benchmarks/bench_*.py matching {a.select!r}", file=sys.stderr)
        return 1
    env = dict(os.environ)
    env.setdefault("PYTHONUNBUFFERED", "1")
    results: list[tuple[str, int, float]] = []
    for path in benches:
        print(f"\n===== {path.name} =====", flush=True)
        t0 = time.monotonic()
        rc = subprocess.call([sys.executable, str(path), *extra], env=env, cwd=HERE.parent)
        results.append((path.name, rc, time.monotonic() - t0))
    print("\n===== benchmarks =====")
    for name, rc, dt in results:
        print(f"  {name:30s} {'ok' if rc == 0 else f'FAILED (exit {rc})':16s} {dt:7.1f} s")
    return 0 if all(rc == 0 for _, rc, _ in results) else 1


if __name__ == "__main__":
    sys.exit(main())
