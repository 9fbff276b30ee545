"""Tuning the gain schedule (eq. 3: alpha_max, k, F_e0; optionally the passive force filter's
gamma_release and C2 of eq. 2) with the offline lockstep of the real core; ROS-free.

Objective (the paper's Fig. 15 metric): nRMSE(F_e - F_h) in free motion and in contact, on the nominal
device, averaged over the named round-trip delays: two objectives, minimised as a Pareto front with optuna
(multi-objective TPE, seeded), and one default weighting (w_free nRMSE_free + w_contact nRMSE_contact,
default 1:1, the sum) that picks the answer from the feasible front.

Constraints, on every scenario of a candidate (each delay x the nominal device and the device off by
+-``device_scale`` in M and in B (Coulomb with B): the four corners), each as a value that is <= 0 when it
holds: the run is stable (:func:`lff_bringup.offline.metrics.summarize`'s criterion), the gain-port
passivity violation (of the configured method, eq. 7-8 with the *true* device for model_based, eq. 10 for
tdpa) <= ``max_violation_J``, the channel's (the TDPN observers W_M and W_S never below zero by more than
that), the force command never reaches ``limits.force`` (no saturation), and the task is done: the slave
follows (RMS of x_m - x_s <= ``max_tracking_m``) and every push of the trajectory makes contact. (Without
the last two the Fig. 15 metric has a degenerate optimum: a slave held back by its channel PC never
touches the wall, so F_e and F_h both stay near zero in the "contact" phase.)

Parallel: the lockstep runs of a batch of candidates are spread over a process pool; the batch size is
fixed (not the number of processes), so a seed gives the same trials whatever ``jobs`` is.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from ..config import NODE_SPECS
from ..offline.lockstep import run_lockstep

__all__ = [
    "DEFAULT_SPACE",
    "EXTRA_SPACE",
    "PAPER_SET",
    "Candidate",
    "Param",
    "Scenario",
    "TuneError",
    "TuneProblem",
    "TuneResult",
    "pareto_front",
    "scenarios",
    "tune",
]

MC = "master_controller"


class TuneError(ValueError):
    """The tuning problem is invalid (bounds, delays, weights, budget)."""


@dataclass(frozen=True)
class Param:
    """One tuned ``master_controller`` parameter: bounds, log scale."""

    name: str
    low: float
    high: float
    log: bool = False


DEFAULT_SPACE: tuple[Param, ...] = (
    Param("gain.alpha_max", 0.0, 4.0),
    Param("gain.k", 0.05, 5.0, log=True),
    Param("gain.f_e0", 0.5, 30.0),
)
EXTRA_SPACE: tuple[Param, ...] = (
    Param("passivity.gamma_release", 0.0, 0.05),
    Param("bilateral.c2", 0.5, 2.0),
)
PAPER_SET: dict[str, float] = {"gain.alpha_max": 1.4, "gain.k": 1.0, "gain.f_e0": 10.0}


@dataclass(frozen=True)
class Scenario:
    """One lockstep run of a candidate: round-trip delay [s] (half each way) and device scales."""

    delay_s: float
    mass_scale: float = 1.0
    damping_scale: float = 1.0

    @property
    def nominal(self) -> bool:
        return self.mass_scale == 1.0 and self.damping_scale == 1.0


def scenarios(delays_s: Sequence[float], device_scale: float) -> list[Scenario]:
    """Per delay: the nominal device first, then the four corners of M, B off by +-``device_scale``."""
    out = []
    for d in delays_s:
        out.append(Scenario(d))
        if device_scale > 0.0:
            for sm in (1.0 - device_scale, 1.0 + device_scale):
                for sb in (1.0 - device_scale, 1.0 + device_scale):
                    out.append(Scenario(d, sm, sb))
    return out


@dataclass(frozen=True)
class TuneProblem:
    """``base``: resolved graph values (config + device); ``delays_s``: round-trip delays [s]; ``space``: the
    tuned parameters; ``weights``: (free, contact) of the default weighting; ``max_violation_J``: the
    passivity bound; ``device_scale``: the device model's uncertainty (fraction); ``max_tracking_m``: the
    bound of the RMS position error x_m - x_s (the slave must follow)."""

    base: Mapping[str, Mapping[str, Any]]
    delays_s: tuple[float, ...] = (0.03,)
    space: tuple[Param, ...] = DEFAULT_SPACE
    weights: tuple[float, float] = (1.0, 1.0)
    max_violation_J: float = 1e-6
    device_scale: float = 0.2
    max_tracking_m: float = 0.03

    def __post_init__(self) -> None:
        if not self.delays_s or any(not (0.0 <= d <= 2.0) for d in self.delays_s):
            raise TuneError(f"delays must be round-trip delays in [0, 2] s, got {self.delays_s}")
        if len(self.weights) != 2 or min(self.weights) < 0.0 or sum(self.weights) <= 0.0:
            raise TuneError(f"weights must be two values >= 0, not both 0, got {self.weights}")
        if not 0.0 <= self.device_scale < 1.0:
            raise TuneError(f"device_scale must be in [0, 1), got {self.device_scale}")
        specs = {s.name: s for s in NODE_SPECS[MC]}
        for p in self.space:
            spec = specs.get(p.name)
            if spec is None:
                raise TuneError(f"{p.name} is not a master_controller parameter")
            lo = -math.inf if spec.min is None else float(spec.min)
            hi = math.inf if spec.max is None else float(spec.max)
            if not (lo <= p.low < p.high <= hi) or (p.log and p.low <= 0.0):
                raise TuneError(f"{p.name}: bounds [{p.low}, {p.high}] must lie in its range [{lo}, {hi}] "
                                "(low < high, > 0 on a log scale)")
        for node in ("master_controller", "master_device_sim", "channel", "slave"):
            if node not in self.base:
                raise TuneError(f"base values lack node {node}")

    @property
    def scenarios(self) -> list[Scenario]:
        return scenarios(self.delays_s, self.device_scale)


def scenario_values(problem: TuneProblem, params: Mapping[str, float], sc: Scenario) -> dict[str, dict[str, Any]]:
    """The resolved values of one run: base, the candidate's parameters, the delay, the device scaled."""
    v = {k: dict(x) for k, x in problem.base.items()}
    v[MC].update({k: float(x) for k, x in params.items()})
    for d in ("forward", "backward"):
        v["channel"][f"{d}.delay_s"] = 0.5 * sc.delay_s
    dv = v["master_device_sim"]
    dv["device.mass"] = float(dv["device.mass"]) * sc.mass_scale
    dv["device.damping"] = float(dv["device.damping"]) * sc.damping_scale
    dv["device.coulomb"] = float(dv["device.coulomb"]) * sc.damping_scale
    return v


def run_scenario(problem: TuneProblem, params: Mapping[str, float], sc: Scenario) -> dict[str, float]:
    """One lockstep run: the Fig. 15 metrics and the constraint values (<= 0 holds)."""
    values = scenario_values(problem, params, sc)
    r = run_lockstep(values)
    m, s = r.metrics, r.series
    limit = float(values[MC]["limits.force"])
    peak_u = float(np.max(np.abs(s["force_command"]), initial=0.0))
    channel = float(max(0.0, -float(np.min(s["w_m"], initial=0.0)), -float(np.min(s["w_s"], initial=0.0))))
    free, contact = float(m["nrmse_free"]), float(m["nrmse_contact"])
    err = s["x_m"] - s["x_s"]
    tracking = float(np.sqrt(np.mean(err * err))) if err.size else 0.0
    return {
        "nrmse_free": free if math.isfinite(free) else math.inf,
        "nrmse_contact": contact if math.isfinite(contact) else math.inf,
        "stable": bool(m["stable"]),
        "violation_J": float(m["passivity_violation_J"]),
        "channel_violation_J": channel,
        "peak_force_command_N": peak_u,
        "force_limit_N": limit,
        "peak_fe_N": float(m["peak_fe_N"]),
        "pc_active_fraction": float(m["pc_active_fraction"]),
        "tracking_rms_m": tracking if math.isfinite(tracking) else math.inf,
        "contact_episodes": int(m["contact_episodes"]),
        "pushes": int(values["master_device_sim"]["trajectory.pushes"]),
        "slave_limited_fraction": float(np.mean(s["slave_limited"])) if s["slave_limited"].size else 0.0,
    }


def constraint_values(runs: Sequence[Mapping[str, float]], max_violation_J: float,
                      max_tracking_m: float = 0.03) -> dict[str, float]:
    """Worst case over a candidate's runs, each <= 0 when the constraint holds."""
    return {
        "tracking_m": max(r["tracking_rms_m"] for r in runs) - max_tracking_m,
        "missed_contacts": float(max(r["pushes"] - r["contact_episodes"] for r in runs)),
        "unstable_runs": float(sum(not r["stable"] for r in runs)),
        "violation_J": max(r["violation_J"] for r in runs) - max_violation_J,
        "channel_violation_J": max(r["channel_violation_J"] for r in runs) - max_violation_J,
        "force_margin_N": max(r["peak_force_command_N"] - r["force_limit_N"] * (1.0 - 1e-9) for r in runs),
    }


@dataclass
class Candidate:
    number: int
    params: dict[str, float]
    objectives: tuple[float, float]
    constraints: dict[str, float]
    runs: list[dict[str, Any]] = field(repr=False, default_factory=list)

    @property
    def feasible(self) -> bool:
        return all(v <= 0.0 for v in self.constraints.values()) and all(math.isfinite(o) for o in self.objectives)

    def score(self, weights: tuple[float, float]) -> float:
        return weights[0] * self.objectives[0] + weights[1] * self.objectives[1]

    def to_dict(self, weights: tuple[float, float]) -> dict[str, Any]:
        return {"number": self.number, "params": self.params, "objectives": list(self.objectives),
                "score": self.score(weights), "feasible": self.feasible, "constraints": self.constraints,
                "runs": self.runs}


def _candidate(problem: TuneProblem, number: int, params: dict[str, float], scs: Sequence[Scenario],
               runs: Sequence[dict[str, float]]) -> Candidate:
    nominal = [r for sc, r in zip(scs, runs, strict=True) if sc.nominal]
    obj = (float(np.mean([r["nrmse_free"] for r in nominal])), float(np.mean([r["nrmse_contact"] for r in nominal])))
    detail = [{**asdict(sc), **r} for sc, r in zip(scs, runs, strict=True)]
    return Candidate(number, params, obj, constraint_values(runs, problem.max_violation_J, problem.max_tracking_m), detail)


_POOL_PROBLEM: TuneProblem | None = None


def _pool_init(problem: TuneProblem) -> None:
    global _POOL_PROBLEM
    _POOL_PROBLEM = problem


def _pool_job(job: tuple[dict[str, float], Scenario]) -> dict[str, float]:
    assert _POOL_PROBLEM is not None
    return run_scenario(_POOL_PROBLEM, *job)


def pareto_front(cands: Sequence[Candidate]) -> list[Candidate]:
    """The feasible candidates no other feasible one dominates (both objectives, minimised)."""
    ok = [c for c in cands if c.feasible]
    front = []
    for c in ok:
        a = c.objectives
        if not any((b.objectives[0] <= a[0] and b.objectives[1] <= a[1] and b.objectives != a) for b in ok):
            front.append(c)
    uniq: dict[tuple[float, float], Candidate] = {}
    for c in sorted(front, key=lambda c: (c.objectives, c.number)):
        uniq.setdefault(c.objectives, c)
    return list(uniq.values())


@dataclass
class TuneResult:
    problem: TuneProblem
    candidates: list[Candidate]
    front: list[Candidate]
    chosen: Candidate | None
    reference: Candidate
    seed: int
    jobs: int
    batch: int
    wall_s: float
    runs: int

    @property
    def runs_per_minute(self) -> float:
        return 60.0 * self.runs / self.wall_s if self.wall_s > 0 else math.inf

    def to_dict(self) -> dict[str, Any]:
        w = self.problem.weights
        p = self.problem
        ref = self.reference.to_dict(w)
        chosen = self.chosen.to_dict(w) if self.chosen else None
        gain = None
        if self.chosen is not None and self.reference.feasible:
            gain = 1.0 - self.chosen.score(w) / self.reference.score(w)
        return {
            "objective": "nRMSE(F_e - F_h) free and contact (Fig. 15, f_ref 20 N), nominal device, mean over delays",
            "weights": list(w), "delays_s": list(p.delays_s), "device_scale": p.device_scale,
            "max_violation_J": p.max_violation_J, "max_tracking_m": p.max_tracking_m,
            "space": [asdict(x) for x in p.space],
            "method": str(p.base[MC]["passivity.method"]),
            "scenarios_per_candidate": len(p.scenarios),
            "seed": self.seed, "jobs": self.jobs, "batch": self.batch, "budget": len(self.candidates),
            "wall_s": self.wall_s, "lockstep_runs": self.runs, "runs_per_minute": self.runs_per_minute,
            "chosen": chosen, "reference_paper_set": ref,
            "improvement_over_paper": gain,
            "front": [c.to_dict(w) for c in self.front],
            "trials": [{k: v for k, v in c.to_dict(w).items() if k != "runs"} for c in self.candidates],
        }


def tune(problem: TuneProblem, *, budget: int = 160, seed: int = 0, jobs: int = 1, batch: int = 8,
         progress: Callable[[str], None] | None = None) -> TuneResult:
    """Search ``budget`` candidates (the paper's set first) with optuna's multi-objective TPE, ``batch``
    candidates at a time, their lockstep runs over ``jobs`` processes."""
    import optuna

    if budget < 1 or batch < 1 or jobs < 1:
        raise TuneError(f"budget, batch and jobs must be >= 1, got {budget}, {batch}, {jobs}")
    optuna.logging.set_verbosity(optuna.logging.WARNING)

    def constraints_of(trial: optuna.trial.FrozenTrial) -> Sequence[float]:
        return trial.user_attrs.get("constraints", (1.0,))

    with warnings.catch_warnings():  # multivariate and constraints_func are flagged experimental
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        sampler = optuna.samplers.TPESampler(seed=seed, multivariate=True, constraints_func=constraints_of,
                                             n_startup_trials=min(2 * batch, max(budget // 4, 1)))
    study = optuna.create_study(directions=["minimize", "minimize"], sampler=sampler)
    space = problem.space
    ref_params = {p.name: PAPER_SET.get(p.name, float(problem.base[MC][p.name])) for p in space}
    ref_params = {k: min(max(v, p.low), p.high) for (k, v), p in zip(ref_params.items(), space, strict=True)}
    study.enqueue_trial(ref_params)
    scs = problem.scenarios
    cands: list[Candidate] = []
    t0 = time.perf_counter()
    n_runs = 0
    ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else mp.get_context()
    pool = ctx.Pool(jobs, initializer=_pool_init, initargs=(problem,)) if jobs > 1 else None
    try:
        while len(cands) < budget:
            trials = [study.ask() for _ in range(min(batch, budget - len(cands)))]
            params = []
            for tr in trials:
                params.append({p.name: float(tr.suggest_float(p.name, p.low, p.high, log=p.log)) for p in space})
            jobs_list = [(pp, sc) for pp in params for sc in scs]
            flat = pool.map(_pool_job, jobs_list) if pool is not None else [run_scenario(problem, *j) for j in jobs_list]
            n_runs += len(flat)
            for i, (tr, pp) in enumerate(zip(trials, params, strict=True)):
                c = _candidate(problem, tr.number, pp, scs, flat[i * len(scs):(i + 1) * len(scs)])
                tr.set_user_attr("constraints", list(c.constraints.values()))
                vals = [o if math.isfinite(o) else 1e3 for o in c.objectives]
                study.tell(tr, vals)
                cands.append(c)
            if progress is not None:
                feas = [c for c in cands if c.feasible]
                best = min((c.score(problem.weights) for c in feas), default=math.nan)
                el = time.perf_counter() - t0
                progress(f"[{len(cands)}/{budget}] feasible {len(feas)}, best weighted nRMSE {best:.4f}; "
                         f"{n_runs} runs in {el:.0f} s ({60.0 * n_runs / el:.0f} runs/min)")
    finally:
        if pool is not None:
            pool.close()
            pool.join()
    wall = time.perf_counter() - t0
    front = pareto_front(cands)
    chosen = min(front, key=lambda c: (c.score(problem.weights), c.number)) if front else None
    return TuneResult(problem, cands, front, chosen, cands[0], seed, jobs, batch, wall, n_runs)


def default_jobs() -> int:
    return max(1, min(os.cpu_count() or 1, 8))
