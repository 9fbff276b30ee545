"""The tuned gain schedule live (issue 13): ``lff-bringup --config config/tuned_nominal.yaml --record`` on the
composed graph, the whole trajectory, gives per-phase RMSE within the live-vs-lockstep band that
test_bringup.py uses for the default set (lockstep at +0 and +3 ms per direction, widened by 15 % of the
nominal plus 0.1 N), stable, and the bag it recorded gives the same metrics through ``lff-analyze``.

Live timing: ``flock /tmp/lff-live.lock scripts/run_tests.sh test/test_tune_live.py``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("rclpy")

import fault_injector as fi  # noqa: E402
from live_helpers import starved_loops  # noqa: E402

from lff_bringup.config import REPO_CONFIG, load_config_file, resolve_graph  # noqa: E402
from lff_bringup.offline.lockstep import run_lockstep  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]

TUNED = REPO_CONFIG / "tuned_nominal.yaml"


def _rt_args() -> list[str]:
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (PermissionError, OSError):
        return []
    return ["--rt-priority", "50"]


def _lockstep(delay_extra_s: float) -> dict:
    values = resolve_graph(load_config_file(TUNED))
    for d in ("forward", "backward"):
        values["channel"][f"{d}.delay_s"] = float(values["channel"][f"{d}.delay_s"]) + delay_extra_s
    return run_lockstep(values).metrics


def test_tuned_set_live_within_the_lockstep_band(tmp_path: Path) -> None:
    tuned = load_config_file(TUNED)["master_controller"]
    assert tuned["gain.alpha_max"] > 1.4  # not the paper's set
    domain = fi.domain_id()
    bag = tmp_path / "bag"
    proc = subprocess.run([sys.executable, "-m", "lff_bringup.bringup", "--compose", *_rt_args(), "--config", str(TUNED),
                           "--record", str(bag), "--quiet", "--domain-id", str(domain)],
                          env=fi.graph_env(domain), cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    s = json.loads((bag / "summary.json").read_text())
    assert s["status"] == "completed", s["status"]
    m = s["metrics"]
    assert m["stable"], m
    assert m["contact_episodes"] >= 1 and m["peak_fe_N"] > 5.0, m
    nominal, slow = _lockstep(0.0), _lockstep(3e-3)
    assert nominal["stable"] and nominal["passivity_violation_J"] <= 1e-6
    out = tmp_path / "analysis"
    a = subprocess.run([sys.executable, "-m", "lff_bringup.bag.analyze", str(bag), "--out", str(out)],
                       capture_output=True, text=True, timeout=180)
    assert a.returncode == 0, a.stderr[-2000:]
    (run,) = json.loads((out / "metrics.json").read_text())["runs"]
    entry = run["metrics"]
    for key in ("rmse_free_N", "rmse_contact_N"):  # the bag says what the run's summary says
        assert entry[key] == pytest.approx(m[key], rel=0.05, abs=0.05), (key, entry[key], m[key])
    band = {}
    for key in ("rmse_free_N", "rmse_contact_N"):
        lo, hi = sorted((nominal[key], slow[key]))
        margin = 0.15 * nominal[key] + 0.1
        band[key] = (lo - margin <= m[key] <= hi + margin, round(m[key], 3), round(lo - margin, 3), round(hi + margin, 3))
    starved = starved_loops(s)
    if starved and not all(ok for ok, *_ in band.values()):
        # seen in CI: contact RMSE 3.15 N against a band up to 3.03 N, on a machine whose composed loop ran late
        pytest.xfail(f"loops did not keep time (rate Hz, longest period ms, late fraction): {starved}; "
                     f"band (ok, live, lo, hi): {band}")
    assert all(ok for ok, *_ in band.values()), (band, s["nodes"].get("master_device_sim"))
