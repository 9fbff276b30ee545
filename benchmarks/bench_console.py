#!/usr/bin/env python3
"""What the live console costs the loop (issue 12): the graph alone against the graph with ``lff-console``
open in headless Chromium, side by side in one run (alternating runs A, B, A, B, ...).

Run (under the live lock, it judges timing): ``flock /tmp/lff-live.lock .venv/bin/python
benchmarks/bench_console.py [--duration 20] [--pairs 2]``. Results also go to results/bench/bench_console.json.

How each number is measured:
- worst-node late fraction: the nodes' own tick statistics (a period over 1.5 ms) from bringup's
  summary.json, the worst of the four nodes; A = ``lff-bringup --compose`` alone, B = the same with
  ``--console PORT`` (the console as its own process, nice +10) and a headless Chromium showing the page for
  the whole run; target: B - A <= 0.5 percentage points (mean over the pairs);
- console CPU: user + system time of the console process (its pid from ``/health``) over the run phase /
  wall time, % of one core; target < 15 %;
- browser frame handling: ``performance.now()`` around the page's handling of each batch frame (parse,
  append to the ring buffers; drawing runs separately, once per animation frame, and is reported apart);
  p50 / p99 / max per batch over the run; target p99 < 5 ms;
- also reported: Chromium's CPU (all its processes), samples the page received against the master's ticks.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
NODES = ("master_device_sim", "master_controller", "channel", "slave")
TARGET_PP = 0.5
TARGET_CPU = 15.0
TARGET_FRAME_MS = 5.0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _cpu_s(pid: int) -> float:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return float("nan")
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _tree(pid: int) -> list[int]:
    """``pid`` and all its descendants (from every process's parent in /proc)."""
    parent: dict[int, int] = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                parent[int(d.name)] = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                pass
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        todo.extend(c for c, pp in parent.items() if pp == p)
    return out


class CpuMeter:
    """CPU seconds of a set of processes, summed over every process seen (a process that exits keeps what
    it had used when last read)."""

    def __init__(self) -> None:
        self.first: dict[int, float] = {}
        self.last: dict[int, float] = {}

    def read(self, pids: list[int]) -> None:
        for p in pids:
            c = _cpu_s(p)
            if c == c:  # not NaN: the process is still there
                self.first.setdefault(p, c)
                self.last[p] = c

    def seconds(self) -> float:
        return sum(self.last[p] - self.first[p] for p in self.last)


def _health(port: int) -> dict[str, Any] | None:
    try:
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/health", timeout=1.0) as r:
            return json.loads(r.read())
    except OSError:
        return None


def _browser(url: str) -> Any:
    from selenium import webdriver

    opts = webdriver.ChromeOptions()
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                f"--user-data-dir={tempfile.mkdtemp(prefix='lff-bench-chromium-')}", "--window-size=1600,1400"):
        opts.add_argument(arg)
    opts.binary_location = shutil.which("chromium") or "chromium"
    os.environ["SE_OFFLINE"] = "true"
    driver = webdriver.Chrome(service=webdriver.ChromeService(shutil.which("chromedriver")), options=opts)
    driver.get(url)
    return driver


VARIANTS = {"alone": (False, False), "console": (True, False), "console+browser": (True, True)}


def run_one(variant: str, duration: float, domain: int, tmp: Path, k: int) -> dict[str, Any]:
    with_console, with_browser = VARIANTS[variant]
    name = f"{variant}-{k}"
    summary = tmp / f"{name}.summary.json"
    port = _free_port()
    cmd = [sys.executable, "-m", "lff_bringup.bringup", "--compose", "--duration", str(duration), "--no-metrics",
           "--quiet", "--summary", str(summary)]
    if with_console:
        cmd += ["--console", str(port)]
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED="1")
    log = tmp / f"{name}.log"
    row: dict[str, Any] = {"run": name, "variant": variant, "console": with_console, "browser": with_browser}
    driver = None
    with open(log, "w") as lf:
        proc = subprocess.Popen(cmd, env=env, stdout=lf, stderr=subprocess.STDOUT, start_new_session=True)
        try:
            if with_console:
                deadline = time.monotonic() + 60
                h = None
                while time.monotonic() < deadline and (h := _health(port)) is None:
                    time.sleep(0.2)
                if h is None:
                    raise RuntimeError("console did not come up: " + log.read_text()[-2000:])
                if with_browser:
                    driver = _browser(f"http://127.0.0.1:{port}/")
                    # the run phase: from the first sample the page shows
                    deadline = time.monotonic() + 60
                    while time.monotonic() < deadline and not driver.execute_script(
                            "return window.lffConsole && window.lffConsole.latest('m') !== null"):
                        time.sleep(0.1)
                cpid = int(_health(port)["pid"])
                console_cpu, browser_cpu = CpuMeter(), CpuMeter()
                console_cpu.read([cpid])
                if driver is not None:
                    browser_cpu.read(_tree(driver.service.process.pid))
                    samples0 = driver.execute_script("return window.lffConsole.perf().samples")
                t0 = t1 = time.monotonic()
            deadline = time.monotonic() + duration + 120
            last_perf = None
            while proc.poll() is None and time.monotonic() < deadline:
                time.sleep(0.5)
                if with_console and _health(port) is not None:  # the run phase (the console stops with the graph)
                    console_cpu.read([cpid])
                    t1 = time.monotonic()
                    if driver is not None:
                        browser_cpu.read(_tree(driver.service.process.pid))
                        last_perf = driver.execute_script("return window.lffConsole.perf()")
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGINT)
                proc.wait(timeout=30)
        finally:
            if driver is not None:
                driver.quit()
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
    if not summary.exists():
        return {**row, "error": f"no summary (exit {proc.returncode}): " + log.read_text()[-2000:]}
    s = json.loads(summary.read_text())
    row["late"] = {n: (s["nodes"].get(n) or {}).get("late_fraction") for n in NODES}
    row["rate_hz"] = {n: (s["nodes"].get(n) or {}).get("rate_hz") for n in NODES}
    vals = [v for v in row["late"].values() if v is not None]
    row["worst_late"] = max(vals) if vals else None
    row["graph_cpu_cores"] = s.get("cpu_cores")
    row["loadavg_1min_after"] = os.getloadavg()[0]
    if with_console:
        wall = t1 - t0
        row["console_cpu_percent"] = 100.0 * console_cpu.seconds() / wall if wall > 0 else None
    if with_console and last_perf is not None:
        row["browser_cpu_percent"] = 100.0 * browser_cpu.seconds() / wall if wall > 0 else None
        row["frame_ms"] = {k: last_perf[k] for k in ("p50", "p99", "max")}
        row["draw_ms_mean"] = last_perf["draw_mean"]
        row["page_samples"] = last_perf["samples"] - samples0
        row["page_dropped_batches"] = last_perf["dropped"]
        mt = (s["nodes"].get("master_controller") or {}).get("ticks")
        row["master_ticks"] = mt
    return row


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=20.0, help="run time of each run [s]")
    ap.add_argument("--pairs", type=int, default=2, help="rounds of runs (one of each variant per round)")
    ap.add_argument("--variants", default="alone,console+browser",
                    help=f"comma separated, of {', '.join(VARIANTS)} (console: without a browser)")
    ap.add_argument("--out", type=Path, default=REPO / "results" / "bench" / "bench_console.json")
    a = ap.parse_args()
    if not shutil.which("chromium") or not shutil.which("chromedriver"):
        print("bench_console: needs Debian's chromium and chromium-driver (make setup installs them as root)")
        return 2
    domain = int(os.environ.get("ROS_DOMAIN_ID", "0") or 0) or (os.getpid() % 100 + 1)
    rows = []
    with tempfile.TemporaryDirectory(prefix="lff-bench-console-") as d:
        for k in range(a.pairs):
            for variant in a.variants.split(","):
                row = run_one(variant, a.duration, domain, Path(d), k)
                rows.append(row)
                print(json.dumps(row), flush=True)
    ok_rows = [r for r in rows if r.get("worst_late") is not None]
    alone = [r["worst_late"] for r in ok_rows if r["variant"] == "alone"]
    withc = [r["worst_late"] for r in ok_rows if r["variant"] == "console+browser"]
    console_only = [r["worst_late"] for r in ok_rows if r["variant"] == "console"]
    mean = lambda xs: sum(xs) / len(xs) if xs else float("nan")  # noqa: E731
    delta_pp = 100.0 * (mean(withc) - mean(alone))
    cpu = [r["console_cpu_percent"] for r in ok_rows if "console_cpu_percent" in r]
    p99 = [r["frame_ms"]["p99"] for r in ok_rows if "frame_ms" in r]
    print()
    print(f"{'run':18s} {'worst late %':>12s} {'console CPU %':>14s} {'browser CPU %':>14s} {'frame p50/p99/max ms':>22s} {'draw ms':>8s} {'load':>5s}")
    for r in ok_rows:
        fr = r.get("frame_ms")
        frs = "%.2f/%.2f/%.1f" % (fr["p50"], fr["p99"], fr["max"]) if fr else "-"
        print(f"{r['run']:18s} {100 * r['worst_late']:12.2f} {r.get('console_cpu_percent') or float('nan'):14.1f} "
              f"{r.get('browser_cpu_percent') or float('nan'):14.1f} {frs:>22s} "
              f"{r.get('draw_ms_mean') or float('nan'):8.1f} {r['loadavg_1min_after']:5.1f}")
    verdict = {
        "late_delta_pp": delta_pp, "late_delta_ok": delta_pp <= TARGET_PP,
        "console_cpu_percent_max": max(cpu) if cpu else None, "console_cpu_ok": bool(cpu) and max(cpu) < TARGET_CPU,
        "frame_ms_p99_max": max(p99) if p99 else None, "frame_ok": bool(p99) and max(p99) < TARGET_FRAME_MS,
    }
    if console_only:
        print(f"\nconsole without a browser: worst-node late {100 * mean(console_only):.2f} % "
              f"({100.0 * (mean(console_only) - mean(alone)):+.2f} pp against alone)")
    print(f"\nworst-node late fraction: alone {100 * mean(alone):.2f} %, with console and browser {100 * mean(withc):.2f} %: "
          f"{delta_pp:+.2f} pp (target <= +{TARGET_PP} pp: {'met' if verdict['late_delta_ok'] else 'NOT met'})")
    if cpu:
        print(f"console process CPU: {', '.join(f'{c:.1f}' for c in cpu)} % of a core (target < {TARGET_CPU} %: "
              f"{'met' if verdict['console_cpu_ok'] else 'NOT met'})")
    if p99:
        print(f"browser frame handling p99: {', '.join(f'{p:.2f}' for p in p99)} ms per batch (target < {TARGET_FRAME_MS} ms: "
              f"{'met' if verdict['frame_ok'] else 'NOT met'})")
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps({"rows": rows, "verdict": verdict, "duration_s": a.duration}, indent=1))
    print(f"written to {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
