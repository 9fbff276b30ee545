"""The paper's experiments (Sec. 2.2 and 5) reproduced offline: the claims of issue 2 must hold."""

from __future__ import annotations

import json

import pytest

from lff_bringup.config import DEFAULT_CONFIG, load_config_file
from lff_bringup.offline.experiment import case_values, check_claims, load_cases, main, run_cases

PAPER_CASES = (
    "fig4_const_nodelay",
    "fig5_const_delay",
    "fig6_noff",
    "fig7_const",
    "fig12_varying_unpassivated",
    "fig13_model_based",
    "fig14_tdpa",
)


@pytest.fixture(scope="module")
def results() -> dict[str, dict]:
    base = load_config_file(DEFAULT_CONFIG) if DEFAULT_CONFIG.is_file() else {}
    cases = load_cases()
    jobs = [(name, case_values(base, cases[name])) for name in PAPER_CASES]
    return {name: res.metrics for name, res, _ in run_cases(jobs, workers=2, progress=False)}


@pytest.fixture(scope="module")
def claims(results: dict[str, dict]) -> dict[str, dict]:
    return {c["claim"]: c for c in check_claims(results)}


EXPECTED_CLAIMS = [
    "fig4 transparent and stable",
    "fig5 unstable",
    "fig12 violates passivity",
    "fig13_model_based stable and passive",
    "fig14_tdpa stable and passive",
] + [
    f"{case} {phase}: <= 1.1x better and <= 0.5x worse of fig6/fig7"
    for case in ("fig13_model_based", "fig14_tdpa")
    for phase in ("free", "contact")
]


@pytest.mark.slow
@pytest.mark.parametrize("claim", EXPECTED_CLAIMS)
def test_paper_claim_holds(claims: dict[str, dict], claim: str) -> None:
    assert claim in claims, f"claim not evaluated: {claim}"
    assert claims[claim]["holds"], claims[claim]["detail"]


@pytest.mark.slow
def test_paper_ordering_of_fig15(results: dict[str, dict]) -> None:
    # Fig. 15: no FF is worst in free motion, constant alpha is worst in contact
    assert results["fig6_noff"]["nrmse_free"] > 2 * results["fig7_const"]["nrmse_free"]
    assert results["fig7_const"]["nrmse_contact"] > 2 * results["fig6_noff"]["nrmse_contact"]
    # the varying gain without passivation creates energy in the gain port, passivation removes it
    assert results["fig12_varying_unpassivated"]["passivity_violation_perceived_J"] > 1e-3
    assert results["fig13_model_based"]["passivity_violation_perceived_J"] <= 1e-9


def test_experiment_cli_writes_results(tmp_path) -> None:
    out = tmp_path / "exp"
    code = main(["--out", str(out), "--cases", "fig14_tdpa", "--set", "master_device_sim.trajectory.pushes=1",
                 "--no-plots", "--quiet", "--jobs", "1"])
    assert code == 0
    (entry,) = json.loads((out / "results.json").read_text())
    for key in ("case", "rmse_free_N", "rmse_contact_N", "nrmse_free", "nrmse_contact", "peak_fe_N", "stable",
                "passivity_violation_J", "pc_active_fraction"):
        assert key in entry
    assert entry["case"] == "fig14_tdpa" and entry["stable"] is True
    header = (out / "fig14_tdpa.csv").read_text().splitlines()[0].split(",")
    assert {"t", "x_d", "x_m", "x_s", "f_h", "f_e", "alpha", "gamma"} <= set(header)


def test_experiment_cli_rejects_bad_input(tmp_path, capsys) -> None:
    assert main(["--out", str(tmp_path), "--cases", "no_such_case", "--quiet"]) == 2
    assert "unknown case" in capsys.readouterr().err
    assert main(["--out", str(tmp_path), "--cases", "fig14_tdpa", "--set", "master_controller.gain.k=-1", "--quiet"]) == 2
    assert "gain.k" in capsys.readouterr().err


def test_sweep_mode_reports_throughput(tmp_path) -> None:
    out = tmp_path / "sweep"
    code = main(["--out", str(out), "--cases", "fig14_tdpa", "--sweep", "master_controller.gain.alpha_max=0.5,1.4",
                 "--set", "master_device_sim.trajectory.pushes=0", "--quiet", "--jobs", "1"])
    assert code == 0
    doc = json.loads((out / "sweep.json").read_text())
    assert len(doc["runs"]) == 2 and doc["runs_per_minute"] > 0
    assert doc["runs"][0]["run"].endswith("[master_controller.gain.alpha_max=0.5]")
