"""``lff-tune`` with a small budget: its answer meets the constraints when re-run independently from the YAML
it wrote (through the real config loader), the seed reproduces the trials whatever the number of processes,
the Pareto front is right, bad input fails clearly. ROS-free."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("optuna")

from lff_bringup.config import load_config_file, resolve_graph
from lff_bringup.offline.lockstep import run_lockstep
from lff_bringup.tuning.tune import (
    Candidate,
    Param,
    TuneError,
    Scenario,
    TuneProblem,
    constraint_values,
    pareto_front,
    run_scenario,
    scenarios,
    tune,
)
from lff_bringup.tuning.tune_cli import main


def test_small_budget_answer_meets_the_constraints(tmp_path: Path, capsys) -> None:
    out = tmp_path / "tune"
    rc = main(["--out", str(out), "--budget", "8", "--batch", "4", "--jobs", "2", "--seed", "3",
               "--delays", "0.03,0.05", "--quiet", "--ros-args", "--log-level", "warn"])
    assert rc == 0, capsys.readouterr().err
    doc = json.loads((out / "tune.json").read_text())
    chosen = doc["chosen"]
    assert chosen["feasible"] and doc["budget"] == 8 and len(doc["trials"]) == 8
    assert doc["scenarios_per_candidate"] == 10 and doc["lockstep_runs"] == 80
    assert doc["trials"][0]["params"] == {"gain.alpha_max": 1.4, "gain.k": 1.0, "gain.f_e0": 10.0}  # paper's set first
    assert chosen["score"] <= doc["reference_paper_set"]["score"] + 1e-12 or not doc["reference_paper_set"]["feasible"]
    assert (out / "tune_front.png").stat().st_size > 10_000
    # the YAML goes through the real loader, holds the chosen gains, and nothing read-only (lff-param load)
    tuned = load_config_file(out / "tuned.yaml")
    assert set(tuned) == {"master_controller"}
    for k, v in chosen["params"].items():
        assert tuned["master_controller"][k] == pytest.approx(v)
    from lff_bringup.config import NODE_SPECS
    read_only = {s.name for s in NODE_SPECS["master_controller"] if s.read_only}
    assert not read_only & set(tuned["master_controller"])
    values = resolve_graph(load_config_file(out / "tuned_full.yaml"))
    # re-run the answer independently on every scenario the constraints name
    limit = float(values["master_controller"]["limits.force"])
    for delay in (0.03, 0.05):
        for sm, sb in ((1.0, 1.0), (0.8, 0.8), (0.8, 1.2), (1.2, 0.8), (1.2, 1.2)):
            v = {k: dict(x) for k, x in values.items()}
            v["channel"]["forward.delay_s"] = v["channel"]["backward.delay_s"] = delay / 2
            dv = v["master_device_sim"]
            dv["device.mass"] *= sm
            dv["device.damping"] *= sb
            dv["device.coulomb"] *= sb
            r = run_lockstep(v)
            m, s = r.metrics, r.series
            assert m["stable"], (delay, sm, sb, m)
            assert m["passivity_violation_J"] <= 1e-6, (delay, sm, sb, m)
            assert np.max(np.abs(s["force_command"])) < limit
            assert np.min(s["w_m"]) >= -1e-6 and np.min(s["w_s"]) >= -1e-6
            assert np.sqrt(np.mean((s["x_m"] - s["x_s"]) ** 2)) <= 0.03  # the slave follows
            assert m["contact_episodes"] >= 2  # and touches the wall on both pushes
    assert "tuned" in capsys.readouterr().out
    # and lff-param load's file reader takes tuned.yaml for the running node
    client = pytest.importorskip("lff_bringup.params.client")
    assert client.read_parameter_file(out / "tuned.yaml", "/master_controller") == pytest.approx(chosen["params"])


def test_seed_reproduces_whatever_the_jobs() -> None:
    base = resolve_graph({})
    problem = TuneProblem(base, delays_s=(0.03,), device_scale=0.0)
    a = tune(problem, budget=6, seed=11, jobs=1, batch=3)
    b = tune(problem, budget=6, seed=11, jobs=2, batch=3)
    c = tune(problem, budget=6, seed=12, jobs=1, batch=3)
    assert [x.params for x in a.candidates] == [x.params for x in b.candidates]
    assert [x.objectives for x in a.candidates] == [x.objectives for x in b.candidates]
    assert [x.params for x in a.candidates][1:] != [x.params for x in c.candidates][1:]


def test_pareto_front() -> None:
    def cand(n: int, f: float, c: float, ok: bool = True) -> Candidate:
        return Candidate(n, {}, (f, c), {"unstable_runs": 0.0 if ok else 1.0})

    cands = [cand(0, 0.1, 0.3), cand(1, 0.2, 0.2), cand(2, 0.3, 0.1), cand(3, 0.25, 0.25), cand(4, 0.05, 0.05, ok=False),
             cand(5, 0.2, 0.2)]
    front = pareto_front(cands)
    assert [c.number for c in front] == [0, 1, 2]  # 3 is dominated, 4 infeasible, 5 a duplicate of 1


def test_scenarios_and_bad_problems() -> None:
    sc = scenarios((0.03, 0.1), 0.2)
    assert len(sc) == 10 and sc[0].nominal and not sc[1].nominal and sc[5].delay_s == 0.1
    base = resolve_graph({})
    with pytest.raises(TuneError, match="delays"):
        TuneProblem(base, delays_s=())
    with pytest.raises(TuneError, match="range"):
        TuneProblem(base, space=(Param("gain.alpha_max", 0.0, 50.0),))
    with pytest.raises(TuneError, match="not a master_controller parameter"):
        TuneProblem(base, space=(Param("gain.nope", 0.0, 1.0),))


def test_cli_bad_input(tmp_path: Path, capsys) -> None:
    assert main(["--out", str(tmp_path), "--delays", "abc"]) == 2
    assert "--delays" in capsys.readouterr().err
    assert main(["--out", str(tmp_path), "--config", str(tmp_path / "missing.yaml")]) == 2
    assert "does not exist" in capsys.readouterr().err
    bad = tmp_path / "dev.yaml"
    bad.write_text("master_device_sim:\n  ros__parameters:\n    device:\n      mass: -1.0\n")
    assert main(["--out", str(tmp_path), "--device", str(bad)]) == 2
    assert "device.mass" in capsys.readouterr().err


def test_a_slave_that_never_reaches_the_wall_is_rejected() -> None:
    """The degenerate optimum of the Fig. 15 metric: on a light device with C2 0.5 and a late gain fall
    the slave's channel PC holds it back, it never touches the wall, and F_e - F_h stays near zero. The
    tracking and contact constraints must reject it while the paper's set on the nominal device passes."""
    light = resolve_graph({"master_device_sim": {"device.mass": 1.5, "device.damping": 0.5, "device.coulomb": 1.0,
                                                 "sensor.bias": 0.4},
                           "master_controller": {"passivity.model_mass": 1.5, "passivity.model_damping": 0.5}})
    degenerate = {"gain.alpha_max": 2.602, "gain.k": 0.105, "gain.f_e0": 29.29, "passivity.gamma_release": 0.00887,
                  "bilateral.c2": 0.505}
    r = run_scenario(TuneProblem(light), degenerate, Scenario(0.03))
    assert r["nrmse_contact"] < 0.05 and r["peak_fe_N"] < 3.0  # what fooled the metric (paper set: ~27 N)
    c = constraint_values([r], 1e-6)
    assert c["tracking_m"] > 0.0 and c["missed_contacts"] > 0.0, c
    ok = run_scenario(TuneProblem(resolve_graph({})), {"gain.alpha_max": 1.4, "gain.k": 1.0, "gain.f_e0": 10.0},
                      Scenario(0.03))
    assert all(v <= 0.0 for v in constraint_values([ok], 1e-6).values())
