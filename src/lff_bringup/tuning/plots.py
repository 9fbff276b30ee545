"""Figures of ``lff-identify`` and ``lff-tune`` (matplotlib, Agg); ROS-free."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .identify import IdentificationResult  # noqa: E402

__all__ = ["plot_front", "plot_identification"]


def plot_identification(result: IdentificationResult, path: Path) -> Path:
    """Left: the force equation y = F_meas + u, filtered, against the fitted model's prediction. Right: held-out
    segments' recorded velocity against the fitted model simulated from the recorded inputs."""
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 4.5))
    y, pred = result.fit_data.get("y"), result.fit_data.get("prediction")
    if y is not None and pred is not None:
        ax1.plot(y, lw=0.8, label="F_meas + u (filtered)")
        ax1.plot(pred, lw=0.8, ls="--", label="M a + B V + F_c tanh(V/v_s) + b")
        ax1.set_xlabel("fit row (decimated samples of the fit segments)")
        ax1.set_ylabel("force [N]")
    est = result.estimates
    lines = [f"{e.name.split('_')[0]} {e.value:.4g} [{e.ci_low:.4g}, {e.ci_high:.4g}] {e.unit}" for e in est.values()]
    ax1.set_title(", ".join(lines[:2]) + "\n" + ", ".join(lines[2:]), fontsize=8)
    ax1.legend(fontsize=8)
    for k, tr in enumerate(result.validation.get("traces", [])):
        ax2.plot(tr["t"], tr["measured"], lw=1.0, color=f"C{k}", label=f"held-out {k}: recorded")
        ax2.plot(tr["t"], tr["simulated"], lw=1.0, ls="--", color=f"C{k}", label=f"held-out {k}: simulated")
    fit = result.validation.get("fit_percent", float("nan"))
    ax2.set_title(f"validation: fitted eq. 6 driven by the recorded force ({fit:.1f} % fit)", fontsize=9)
    ax2.set_xlabel("time in segment [s]")
    ax2.set_ylabel("V_m [m/s]")
    ax2.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_front(trials: Sequence[Mapping[str, Any]], front: Sequence[Mapping[str, Any]], chosen: Mapping[str, Any] | None,
               reference: Mapping[str, Any] | None, path: Path) -> Path:
    """nRMSE contact over nRMSE free of every candidate (feasible or not), the Pareto front of the
    feasible ones, the chosen (default weighting) candidate and the paper's set."""
    fig, ax = plt.subplots(figsize=(7, 5.5))
    def finite(t: Mapping[str, Any]) -> bool:
        return bool(t.get("objectives")) and all(o is not None and np.isfinite(o) for o in t["objectives"])

    ok = [t for t in trials if t.get("feasible") and finite(t)]
    bad = [t for t in trials if not t.get("feasible") and finite(t)]
    if bad:
        b = np.array([t["objectives"] for t in bad])
        ax.scatter(b[:, 0], b[:, 1], s=10, c="0.75", marker="x", label=f"violates a constraint ({len(bad)})")
    if ok:
        a = np.array([t["objectives"] for t in ok])
        ax.scatter(a[:, 0], a[:, 1], s=12, c="C0", alpha=0.6, label=f"feasible ({len(ok)})")
    if front:
        f = np.array(sorted(t["objectives"] for t in front))
        ax.plot(f[:, 0], f[:, 1], "-o", c="C1", ms=5, label=f"Pareto front ({len(front)})")
    if chosen is not None:
        ax.scatter(*chosen["objectives"], s=120, marker="*", c="C3", zorder=5, label="chosen (default weighting)")
    if reference is not None and reference.get("objectives"):
        ax.scatter(*reference["objectives"], s=80, marker="D", c="k", zorder=5, label="paper's set")
    ax.set_xlabel("nRMSE(F_e - F_h), free motion")
    ax.set_ylabel("nRMSE(F_e - F_h), contact")
    ax.set_title("lff-tune: candidates on the nominal device (mean over the delays)", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
