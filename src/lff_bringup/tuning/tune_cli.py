"""``lff-tune [--config FILE] [--device identify.yaml] [--delays 0.03,0.1] [--budget N] [--seed S] [--jobs N]
--out DIR``: the gain schedule's parameters for a device and a link, by the offline lockstep.

Searches alpha_max, k and F_e0 (eq. 3; ``--extra``: also the passive force filter's gamma_release and C2)
for the graph of ``--config`` (default ``config/lff.yaml``) with the device of ``--device`` (the YAML
``lff-identify`` writes: ``passivity.model_*`` and the sim's ``device.*``), at the round-trip delays of
``--delays`` (default: the config's forward + backward delay), every candidate checked on the nominal
device and the device off by +-``--device-scale`` (see :mod:`lff_bringup.tuning.tune`). Writes to ``DIR``:

- ``tune.json``: every trial (parameters, objectives, constraints), the Pareto front, the chosen set (the
  default weighting), the paper's set on the same scenarios, the throughput;
- ``tune_front.png``: the front;
- ``tuned.yaml``: the chosen gains and the device of ``--device`` (``ros__parameters``; none read-only):
  for ``lff-param load`` into a running graph, or ``lff-bringup --config`` on the default config;
- ``tuned_full.yaml``: ``--config``'s values with those merged: ``lff-bringup --config`` for that graph.

Exit status 0; 1 when no candidate met the constraints; 2 on bad input.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from lff_bringup.config import (
    DEFAULT_CONFIG,
    ConfigError,
    load_config_file,
    resolve_graph,
    to_ros_yaml,
)

from .tune import (
    DEFAULT_SPACE,
    EXTRA_SPACE,
    MC,
    TuneError,
    TuneProblem,
    TuneResult,
    default_jobs,
    tune,
)

__all__ = ["main", "merge_overrides", "write_outputs"]


def _split_ros_args(argv: Sequence[str]) -> list[str]:
    argv = list(argv)
    if "--ros-args" in argv:
        i = argv.index("--ros-args")
        rest = argv[i + 1:]
        return argv[:i] + (rest[rest.index("--") + 1:] if "--" in rest else [])
    return argv


def _floats(text: str, what: str) -> tuple[float, ...]:
    try:
        vals = tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError as exc:
        raise TuneError(f"{what}: comma-separated numbers expected, got {text!r}") from exc
    if not vals or not all(math.isfinite(v) for v in vals):
        raise TuneError(f"{what}: finite numbers expected, got {text!r}")
    return vals


def _jsonable(obj: Any) -> Any:
    """JSON without NaN/Infinity (not JSON): non-finite numbers become null."""
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, bool) or obj is None or isinstance(obj, str):
        return obj
    if isinstance(obj, (int, float)) or hasattr(obj, "__float__"):
        f = float(obj)
        if float(f).is_integer() and isinstance(obj, int):
            return int(obj)
        return f if math.isfinite(f) else None
    return obj


def merge_overrides(*layers: Mapping[str, Mapping[str, Any]]) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    for layer in layers:
        for node, params in layer.items():
            out.setdefault(node, {}).update(params)
    return out


def write_outputs(result: TuneResult, out: Path, config: Mapping[str, Mapping[str, Any]],
                  device: Mapping[str, Mapping[str, Any]], plot: bool = True) -> dict[str, Path]:
    out.mkdir(parents=True, exist_ok=True)
    doc = result.to_dict()
    paths = {"json": out / "tune.json"}
    paths["json"].write_text(json.dumps(_jsonable(doc), indent=2))
    if result.chosen is not None:
        gains = {MC: dict(result.chosen.params)}
        tuned = merge_overrides(device, gains)
        head = (f"# lff-tune: {', '.join(f'{k} {v:.4g}' for k, v in result.chosen.params.items())}; nRMSE free "
                f"{result.chosen.objectives[0]:.4f}, contact {result.chosen.objectives[1]:.4f} (paper's set "
                f"{result.reference.objectives[0]:.4f}, {result.reference.objectives[1]:.4f}) at round-trip delays "
                f"{', '.join(f'{d:g}' for d in result.problem.delays_s)} s\n")
        for name, layers in (("tuned.yaml", (tuned,)), ("tuned_full.yaml", (config, tuned))):
            p = out / name
            p.write_text(head + to_ros_yaml(merge_overrides(*layers)))
            resolve_graph(load_config_file(p))  # what lff-bringup --config does with it
            paths[name] = p
    if plot:
        try:
            from . import plots
        except ImportError:
            return paths
        w = result.problem.weights
        paths["png"] = plots.plot_front(doc["trials"], [c.to_dict(w) for c in result.front],
                                        result.chosen.to_dict(w) if result.chosen else None,
                                        result.reference.to_dict(w), out / "tune_front.png")
    return paths


def main(argv: Sequence[str] | None = None) -> int:
    own = _split_ros_args(sys.argv[1:] if argv is None else argv)
    ap = argparse.ArgumentParser(prog="lff-tune", description=__doc__.split("\n\n")[0],
                                 epilog="Arguments after --ros-args are accepted and ignored (no node is started).")
    ap.add_argument("--out", type=Path, required=True, help="output directory")
    ap.add_argument("--config", type=Path, default=None, help=f"graph config YAML (default {DEFAULT_CONFIG.name})")
    ap.add_argument("--device", type=Path, default=None, help="device YAML (lff-identify's identify.yaml)")
    ap.add_argument("--delays", default=None, help="round-trip delays [s], comma separated (default: the config's)")
    ap.add_argument("--budget", type=int, default=160, help="candidates to evaluate (default 160)")
    ap.add_argument("--seed", type=int, default=0, help="optimiser seed (default 0)")
    ap.add_argument("--jobs", type=int, default=default_jobs(), help="worker processes (default: the cores)")
    ap.add_argument("--batch", type=int, default=8, help="candidates asked per round (fixed: the seed alone decides the trials)")
    ap.add_argument("--weights", default="1,1", help="default weighting of nRMSE free, contact (default 1,1)")
    ap.add_argument("--device-scale", type=float, default=0.2, help="device model uncertainty, fraction of M and B (default 0.2)")
    ap.add_argument("--max-violation", type=float, default=1e-6, help="passivity bound [J] (default 1e-6)")
    ap.add_argument("--max-tracking", type=float, default=0.03, help="bound of the RMS x_m - x_s [m] (default 0.03: a quarter of the free stroke)")
    ap.add_argument("--extra", action="store_true", help="also tune passivity.gamma_release and bilateral.c2")
    ap.add_argument("--no-plot", action="store_true")
    ap.add_argument("--quiet", action="store_true", help="no progress lines")
    args = ap.parse_args(own)
    try:
        config_path = args.config or (DEFAULT_CONFIG if DEFAULT_CONFIG.is_file() else None)
        config = load_config_file(config_path) if config_path else {}
        device = load_config_file(args.device) if args.device else {}
        base = resolve_graph(merge_overrides(config, device))
        if args.delays is None:
            delays = (float(base["channel"]["forward.delay_s"]) + float(base["channel"]["backward.delay_s"]),)
        else:
            delays = _floats(args.delays, "--delays")
        weights = _floats(args.weights, "--weights")
        if len(weights) != 2:
            raise TuneError(f"--weights: two values (free, contact), got {args.weights!r}")
        problem = TuneProblem(base, delays_s=delays, space=DEFAULT_SPACE + (EXTRA_SPACE if args.extra else ()),
                              weights=(weights[0], weights[1]), max_violation_J=args.max_violation,
                              device_scale=args.device_scale, max_tracking_m=args.max_tracking)
        if args.budget < 1 or args.jobs < 1 or args.batch < 1:
            raise TuneError("--budget, --jobs and --batch must be >= 1")
    except (ConfigError, TuneError) as exc:
        print(f"lff-tune: {exc}", file=sys.stderr)
        return 2
    n_sc = len(problem.scenarios)
    if not args.quiet:
        print(f"lff-tune: {args.budget} candidates x {n_sc} lockstep runs (delays {', '.join(f'{d:g}' for d in delays)} s, "
              f"device +-{100 * args.device_scale:g} %), method {base[MC]['passivity.method']}, {args.jobs} jobs, "
              f"seed {args.seed}", file=sys.stderr)
    result = tune(problem, budget=args.budget, seed=args.seed, jobs=args.jobs, batch=args.batch,
                  progress=None if args.quiet else (lambda line: print(line, file=sys.stderr, flush=True)))
    paths = write_outputs(result, args.out, config, device, plot=not args.no_plot)
    ref = result.reference
    w = problem.weights
    print(f"{'set':<10s} {'alpha_max':>9s} {'k':>7s} {'F_e0':>7s} {'nRMSE free':>10s} {'contact':>8s} {'weighted':>9s} feasible")
    for label, c in (("paper", ref), ("tuned", result.chosen)):
        if c is None:
            print(f"{label:<10s} (no candidate met the constraints)")
            continue
        p = c.params
        print(f"{label:<10s} {p['gain.alpha_max']:9.3f} {p['gain.k']:7.3f} {p['gain.f_e0']:7.2f} {c.objectives[0]:10.4f} "
              f"{c.objectives[1]:8.4f} {c.score(w):9.4f} {c.feasible}")
    if result.chosen is not None and ref.feasible:
        print(f"tuned vs paper: {100 * (1 - result.chosen.score(w) / ref.score(w)):.1f} % lower weighted nRMSE; "
              f"front of {len(result.front)}; {result.runs} runs in {result.wall_s:.1f} s ({result.runs_per_minute:.0f} runs/min)")
    print(f"-> {', '.join(str(p) for p in paths.values())}")
    return 0 if result.chosen is not None else 1


if __name__ == "__main__":
    raise SystemExit(main())
