"""Figures of a run, shared by ``lff-analyze`` (bags) and the offline experiment (lockstep series).

- :func:`plot_run`: like the paper's Figs. 4-7 and 12-14: positions x_d (dashed), x_m, x_s and the wall,
  forces F_h and F_e over time, and below them the local force feedback gain alpha and the injected
  damping gamma. Contact phases (``phase_contact``) are shaded.
- :func:`plot_fig15`: the paper's Fig. 15, normalised RMSE of F_e - F_h per phase (free motion, contact)
  for every case side by side.

Matplotlib's object API with the Agg canvas is used (no pyplot state, no display needed, safe in threads).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["plot_run", "plot_fig15", "case_label"]

_COLORS = {"x_d": "tab:blue", "x_m": "tab:green", "x_s": "tab:orange", "wall": "black",
           "f_h": "tab:blue", "f_e": "tab:red", "alpha": "tab:purple", "gamma": "tab:brown"}


def _figure(width: float, height: float) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=110)
    FigureCanvasAgg(fig)
    return fig


def _get(series: Mapping[str, Any], key: str, n: int) -> np.ndarray | None:
    v = series.get(key)
    if v is None:
        return None
    a = np.asarray(v, dtype=float)
    if a.ndim > 1:
        a = a[:, 0]
    return a if a.size == n else None


def _shade_contact(axes: Sequence[Any], t: np.ndarray, contact: np.ndarray | None) -> None:
    if contact is None or not contact.any():
        return
    c = contact.astype(np.int8)
    edges = np.flatnonzero(np.diff(np.concatenate(([0], c, [0]))))
    for start, end in zip(edges[::2], edges[1::2]):
        t0, t1 = t[start], t[min(end, t.size) - 1]
        for ax in axes:
            ax.axvspan(t0, t1, color="0.92", zorder=0, lw=0)


def plot_run(series: dict[str, np.ndarray], title: str, path: str | Path, *,
             wall_position: float | None = None) -> Path:
    """Draw one run and save it as PNG at ``path``; returns the path.

    ``series`` keys (1-D arrays on one time base ``t`` [s]; missing ones are left out): ``x_d``, ``x_m``,
    ``x_s`` [m], ``f_h``, ``f_e`` [N], ``alpha`` [1], ``gamma`` [N s/m], optional ``phase_contact`` (shaded)
    and ``x_wall`` (scalar or array) for the wall line; ``wall_position`` overrides ``x_wall``.
    """
    t = np.asarray(series["t"], dtype=float)
    n = t.size
    fig = _figure(10.0, 8.0)
    gs = fig.add_gridspec(4, 1, height_ratios=[2.2, 2.2, 1.0, 1.0], hspace=0.12)
    ax_x = fig.add_subplot(gs[0])
    ax_f = fig.add_subplot(gs[1], sharex=ax_x)
    ax_a = fig.add_subplot(gs[2], sharex=ax_x)
    ax_g = fig.add_subplot(gs[3], sharex=ax_x)
    contact = series.get("phase_contact")
    contact_mask = (np.asarray(contact, dtype=float) > 0.5) if contact is not None and np.size(contact) == n else None
    _shade_contact((ax_x, ax_f, ax_a, ax_g), t, contact_mask)

    styles = {"x_d": dict(ls="--", lw=1.2, label="$X_d$"), "x_m": dict(lw=1.2, label="$X_m$"),
              "x_s": dict(lw=1.0, label="$X_s$")}
    for key, style in styles.items():
        y = _get(series, key, n)
        if y is not None:
            ax_x.plot(t, y, color=_COLORS[key], **style)
    wall = wall_position
    if wall is None and series.get("x_wall") is not None:
        w = np.asarray(series["x_wall"], dtype=float).reshape(-1)
        wall = float(w[0]) if w.size else None
    if wall is not None and math.isfinite(wall):
        ax_x.axhline(wall, color=_COLORS["wall"], lw=1.0, label="$X_w$")
    ax_x.set_ylabel("position [m]")
    ax_x.legend(loc="upper left", fontsize=8, ncol=4)
    ax_x.set_title(title, fontsize=11)

    for key, label in (("f_h", "$F_h$"), ("f_e", "$F_e$")):
        y = _get(series, key, n)
        if y is not None:
            ax_f.plot(t, y, color=_COLORS[key], lw=1.0, label=label)
    ax_f.set_ylabel("force [N]")
    ax_f.legend(loc="upper left", fontsize=8, ncol=2)

    for ax, key, label in ((ax_a, "alpha", r"$\alpha$"), (ax_g, "gamma", r"$\gamma$ [N s/m]")):
        y = _get(series, key, n)
        if y is not None:
            ax.plot(t, y, color=_COLORS[key], lw=1.0)
        ax.set_ylabel(label)
    for ax in (ax_x, ax_f, ax_a, ax_g):
        ax.grid(True, lw=0.3, alpha=0.6)
        if ax is not ax_g:
            ax.tick_params(labelbottom=False)
    ax_g.set_xlabel("time [s]")
    if n:
        ax_g.set_xlim(float(t[0]), float(t[-1]))
    fig.subplots_adjust(left=0.09, right=0.98, top=0.95, bottom=0.07)
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    return out


def case_label(result: Mapping[str, Any], index: int = 0) -> str:
    """The name a result is shown under: ``label``, ``case`` or ``name`` (else ``run <i>``)."""
    for key in ("label", "case", "name"):
        if result.get(key):
            return str(result[key])
    return f"run {index + 1}"


def plot_fig15(results: list[dict], path: str | Path) -> Path:
    """Fig. 15: normalised RMSE of F_e - F_h per phase, one bar per case; saves a PNG, returns the path.

    Each result needs ``nrmse_free`` and ``nrmse_contact`` (as :func:`lff_bringup.offline.metrics.summarize` returns)
    and a name (``label``, ``case`` or ``name``). Unstable runs (``stable`` False) are hatched; NaN
    (phase absent) bars are left empty.
    """
    labels = [case_label(r, i) for i, r in enumerate(results)]
    phases = (("nrmse_free", "free motion"), ("nrmse_contact", "contact"))
    n = max(len(results), 1)
    fig = _figure(max(6.0, 1.2 + 0.9 * n), 4.2)
    ax = fig.add_subplot(1, 1, 1)
    width = 0.8 / n
    cmap = _cmap(n)
    for i, (r, label) in enumerate(zip(results, labels)):
        vals = [float(r.get(key, float("nan"))) for key, _ in phases]
        xs = np.arange(len(phases)) - 0.4 + width * (i + 0.5)
        unstable = r.get("stable") is False
        bars = ax.bar(xs, [v if math.isfinite(v) else 0.0 for v in vals], width * 0.92, color=cmap[i],
                      edgecolor="black", lw=0.5, hatch="//" if unstable else None,
                      label=label + (" (unstable)" if unstable else ""))
        for b, v in zip(bars, vals):
            if math.isfinite(v):
                ax.annotate(f"{v:.2f}", (b.get_x() + b.get_width() / 2, b.get_height()), ha="center",
                            va="bottom", fontsize=6, xytext=(0, 1), textcoords="offset points")
    ax.set_xticks(np.arange(len(phases)))
    ax.set_xticklabels([p for _, p in phases])
    ax.set_ylabel(r"nRMSE($F_e - F_h$)")
    ax.set_title("Normalised RMSE of $F_e - F_h$ per phase (Fig. 15)", fontsize=11)
    ax.grid(True, axis="y", lw=0.3, alpha=0.6)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.subplots_adjust(left=0.1, right=0.72 if n > 1 else 0.75, top=0.9, bottom=0.12)
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    return out


def _cmap(n: int) -> list[Any]:
    from matplotlib import colormaps

    cm = colormaps["tab10" if n <= 10 else "tab20"]
    return [cm(i % cm.N) for i in range(n)]
