"""Identification of the haptic device model of eq. 6 from recorded force, command and velocity; ROS-free.

Model (paper eq. 6; the controller's whole actuator command u = alpha F_h - F~_m - gamma V_m is what the
device receives, so alpha, F~_m and gamma need not be known):

    M dV/dt = F_h + u - B V - F_mu(V),      F_mu(V) = F_c tanh(V / v_s)   (smoothed Coulomb friction)

The handle F/T sensor reads F_meas = F_h + b (bias b). For a fixed smoothing velocity v_s the model is
linear in theta = (M, B, F_c, b):

    y := F_meas + u = M a + B V + F_c tanh(V / v_s) + b,      a = dV/dt.

Data: one row per integration step k of the device (:class:`DeviceRecording`): V_k at its start, the
command u_k applied over it, the sensor's reading of the interaction force over it (sampled at the start
of the next tick) and a_k = (V_{k+1} - V_k) / dt_k, exact for the device sim's semi-implicit Euler and the
finite-difference estimate on hardware.

Filtering: every column (y and each regressor) goes through the same zero-phase Butterworth low-pass
(``scipy.signal.sosfiltfilt``) per segment. A linear filter applied to both sides keeps the equation exact
(the friction regressor is formed before filtering), and removes the sensor noise and the noise the
difference puts on a above the cutoff, far above the operator's motion (< 1 Hz). The filtered columns are
decimated to ~4x the cutoff, so neighbouring rows are nearly independent.

Segments (:func:`select_segments`): the recording is cut into windows of ``segment_s`` at gaps in time
(late ticks shorter than ``max_gap_s`` are resampled onto a uniform grid instead);
a window is dropped, with its reason, when it holds non-finite samples, a saturated command or F/T sample,
contact (|F_e| above a threshold, dilated), too little motion (RMS velocity below ``v_min_m_s``) or is
shorter than ``min_segment_s``. Every ``holdout_every``-th kept window is held out for validation.

Fit (:func:`identify`): ordinary least squares on the fit windows; v_s by profile least squares (the
residual sum of squares minimised over log v_s, bounded) unless given. Confidence intervals: Newey-West
(HAC) standard errors within windows (residuals of filtered data are correlated), Student t quantile.
Quality: R^2 and the residual RMS of the force equation. Validation: each held-out window simulated
through the fitted model, driven by its recorded F_meas and u from its recorded initial velocity, against
its recorded velocity (RMSE, and fit % = 100 (1 - |V - V_sim| / |V - mean V|)).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import optimize, signal, stats

__all__ = [
    "PARAMETERS",
    "DeviceRecording",
    "Estimate",
    "IdentificationError",
    "IdentificationResult",
    "IdentifyOptions",
    "NoUsableData",
    "Segment",
    "config_overrides",
    "identify",
    "select_segments",
    "simulate_velocity",
]

FloatArray = NDArray[np.float64]

# theta, in regressor order, with units
PARAMETERS: tuple[tuple[str, str], ...] = (
    ("mass_kg", "kg"), ("damping_Ns_m", "N s/m"), ("coulomb_N", "N"), ("sensor_bias_N", "N"),
)


class IdentificationError(ValueError):
    """The data cannot identify the model (bad input or options); the message says what is missing."""


class NoUsableData(IdentificationError):
    """No segment survived the selection; the message lists why each was dropped."""


@dataclass(frozen=True)
class DeviceRecording:
    """One recording, one row per device integration step k (module docstring).

    ``t`` [s] start of the step, ``v`` [m/s] velocity at its start, ``v_next`` [m/s] at its end, ``u`` [N]
    the command applied over it, ``f_meas`` [N] the handle sensor's reading of the interaction force over it
    (bias and noise included). Optional ``f_e`` [N]: the environment force (received), for contact.
    ``u_limit_N`` / ``f_limit_N``: the command bound and the F/T saturation (inf: unknown). ``excluded``:
    further per-sample reasons to drop a window ({reason: mask}, e.g. the controller not active)."""

    t: FloatArray
    v: FloatArray
    v_next: FloatArray
    u: FloatArray
    f_meas: FloatArray
    f_e: FloatArray | None = None
    label: str = ""
    u_limit_N: float = math.inf
    f_limit_N: float = math.inf
    excluded: Mapping[str, NDArray[np.bool_]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = np.asarray(self.t).shape
        for name in ("v", "v_next", "u", "f_meas") + (("f_e",) if self.f_e is not None else ()):
            if np.asarray(getattr(self, name)).shape != n:
                raise IdentificationError(f"{self.label or 'recording'}: {name} has shape "
                                          f"{np.asarray(getattr(self, name)).shape}, t has {n}")
        if len(n) != 1:
            raise IdentificationError(f"{self.label or 'recording'}: 1-D arrays expected, got shape {n}")

    @classmethod
    def from_ticks(cls, t: FloatArray, f_h: FloatArray, v: FloatArray, u: FloatArray, *,
                   f_e: FloatArray | None = None, label: str = "", u_limit_N: float = math.inf,
                   f_limit_N: float = math.inf,
                   excluded: Mapping[str, NDArray[np.bool_]] | None = None) -> DeviceRecording:
        """From per-tick samples as the master controller logs them (``MasterState``, or the lockstep's
        series): F_h and V sensed at the start of tick k, u sent at tick k. Step k then runs from V_k to
        V_{k+1} under u_k, and its interaction force is the sample of tick k + 1; the last tick is dropped."""
        t, f_h, v, u = (np.asarray(a, dtype=np.float64) for a in (t, f_h, v, u))
        if t.size < 2:
            raise IdentificationError(f"{label or 'recording'}: {t.size} samples, need at least 2")
        fe = None if f_e is None else np.asarray(f_e, dtype=np.float64)[:-1]
        ex = {k: np.asarray(m, dtype=bool)[:-1] for k, m in (excluded or {}).items()}
        return cls(t[:-1], v[:-1], v[1:], u[:-1], f_h[1:], fe, label, u_limit_N, f_limit_N, ex)

    @property
    def duration_s(self) -> float:
        return float(self.t[-1] - self.t[0]) if self.t.size > 1 else 0.0


@dataclass(frozen=True)
class IdentifyOptions:
    """cutoff_hz: zero-phase low-pass cutoff [Hz] (order ``filter_order``); segment_s / min_segment_s:
    window length and the shortest usable one [s]; edge_s: trimmed at each window end after filtering [s];
    v_min_m_s: RMS velocity below which a window has no motion [m/s]; contact_threshold_N, contact_hold_s:
    |F_e| above the threshold, dilated by the hold on both sides, is contact; saturation_fraction: |u| or
    |F_meas| at or above this fraction of its bound is saturated; holdout_every: every n-th kept window is
    held out (0: none); v_smooth_m_s: fixed Coulomb smoothing velocity [m/s] (None: fitted within
    ``v_smooth_bounds_m_s``); confidence: of the intervals; hac_lags: Newey-West lags (decimated rows);
    max_gap_s: a longer step between samples splits the recording (shorter late ticks, as on a loaded live
    graph, are resampled: each window is interpolated onto a uniform grid at the median period)."""

    cutoff_hz: float = 8.0
    filter_order: int = 4
    segment_s: float = 2.0
    min_segment_s: float = 1.0
    edge_s: float = 0.1
    v_min_m_s: float = 0.02
    contact_threshold_N: float = 1.0
    contact_hold_s: float = 0.1
    saturation_fraction: float = 0.98
    holdout_every: int = 4
    v_smooth_m_s: float | None = None
    v_smooth_bounds_m_s: tuple[float, float] = (1e-4, 0.05)
    confidence: float = 0.95
    hac_lags: int = 4
    max_gap_s: float = 0.05

    def __post_init__(self) -> None:
        if not (self.cutoff_hz > 0 and self.segment_s > 0 and 0 < self.min_segment_s <= self.segment_s):
            raise IdentificationError("cutoff_hz, segment_s > 0 and 0 < min_segment_s <= segment_s required")
        if not 0.0 < self.confidence < 1.0:
            raise IdentificationError(f"confidence must be in (0, 1), got {self.confidence}")
        lo, hi = self.v_smooth_bounds_m_s
        if not 0.0 < lo < hi:
            raise IdentificationError(f"v_smooth_bounds_m_s must satisfy 0 < lo < hi, got {self.v_smooth_bounds_m_s}")
        if self.v_smooth_m_s is not None and not self.v_smooth_m_s > 0.0:
            raise IdentificationError(f"v_smooth_m_s must be > 0, got {self.v_smooth_m_s}")


@dataclass(frozen=True)
class Segment:
    """One window of one recording: samples ``start:stop``; ``use``: fit, validation or dropped."""

    recording: int
    label: str
    start: int
    stop: int
    t0_s: float
    t1_s: float
    use: str
    reason: str = ""
    v_rms_m_s: float = 0.0


@dataclass(frozen=True)
class Estimate:
    name: str
    unit: str
    value: float
    std_error: float
    ci_low: float
    ci_high: float


@dataclass
class IdentificationResult:
    estimates: dict[str, Estimate]
    v_smooth_m_s: float
    v_smooth_fitted: bool
    quality: dict[str, float]
    validation: dict[str, Any]
    segments: list[Segment]
    options: IdentifyOptions
    warnings: list[str] = field(default_factory=list)
    # filtered, decimated fit data (y, prediction) for the plot
    fit_data: dict[str, FloatArray] = field(default_factory=dict, repr=False)

    def value(self, name: str) -> float:
        return self.estimates[name].value

    def to_dict(self) -> dict[str, Any]:
        dropped: dict[str, int] = {}
        for s in self.segments:
            if s.use == "dropped":
                key = s.reason.split(":")[0]
                dropped[key] = dropped.get(key, 0) + 1
        return {
            "model": "M dV/dt = F_h + u - B V - F_c tanh(V / v_s); F_meas = F_h + b (paper eq. 6)",
            "estimates": {k: asdict(e) for k, e in self.estimates.items()},
            "confidence": self.options.confidence,
            "coulomb_v_smooth_m_s": self.v_smooth_m_s,
            "coulomb_v_smooth_fitted": self.v_smooth_fitted,
            "quality": self.quality,
            "validation": self.validation,
            "segments": {"fit": sum(s.use == "fit" for s in self.segments),
                         "validation": sum(s.use == "validation" for s in self.segments),
                         "dropped": dropped,
                         "list": [asdict(s) for s in self.segments]},
            "options": asdict(self.options),
            "warnings": list(self.warnings),
        }


# --------------------------------------------------------------------------- segment selection


def _dilate(mask: NDArray[np.bool_], n: int) -> NDArray[np.bool_]:
    if n <= 0 or not mask.any():
        return mask.copy()
    c = np.concatenate(([0], np.cumsum(mask.astype(np.int64))))
    idx = np.arange(mask.size)
    return (c[np.clip(idx + n + 1, 0, mask.size)] - c[np.clip(idx - n, 0, mask.size)]) > 0


def _flags(rec: DeviceRecording, opts: IdentifyOptions, dt: float) -> dict[str, NDArray[np.bool_]]:
    """Per-sample reasons to drop a window, in the order they are reported."""
    cols = [rec.t, rec.v, rec.v_next, rec.u, rec.f_meas]
    finite = np.logical_and.reduce([np.isfinite(c) for c in cols])
    flags = {"non-finite": ~finite}
    sat = np.zeros(rec.t.size, dtype=bool)
    with np.errstate(invalid="ignore"):
        if math.isfinite(rec.u_limit_N):
            sat |= np.abs(rec.u) >= opts.saturation_fraction * rec.u_limit_N
        if math.isfinite(rec.f_limit_N):
            sat |= np.abs(rec.f_meas) >= opts.saturation_fraction * rec.f_limit_N
    flags["saturation"] = sat
    if rec.f_e is not None:
        with np.errstate(invalid="ignore"):
            raw = np.abs(rec.f_e) > opts.contact_threshold_N
        flags["contact"] = _dilate(raw, round(opts.contact_hold_s / dt))
    for name, mask in rec.excluded.items():
        m = np.asarray(mask, dtype=bool)
        if m.shape != rec.t.shape:
            raise IdentificationError(f"{rec.label or 'recording'}: excluded[{name!r}] has shape {m.shape}, t has {rec.t.shape}")
        flags[name] = m
    return flags


def _median_dt(rec: DeviceRecording) -> float:
    d = np.diff(rec.t)
    d = d[np.isfinite(d) & (d > 0)]
    if d.size == 0:
        raise IdentificationError(f"{rec.label or 'recording'}: no increasing time stamps")
    return float(np.median(d))


def select_segments(recordings: Sequence[DeviceRecording], opts: IdentifyOptions = IdentifyOptions()) -> list[Segment]:
    """Segments of every recording in time order, with their use (fit / validation / dropped) and the
    reason of a drop. Flagged samples (non-finite, saturation, contact, ``excluded``) form dropped stretches
    named by their first reason, and cut the rest, like gaps in time, into runs; each run is split into
    windows of ``segment_s`` (a tail shorter than ``min_segment_s`` joins the window before it), and a window
    is dropped when it is too short or has no motion."""
    out: list[Segment] = []
    kept = 0
    for ri, rec in enumerate(recordings):
        if rec.t.size < 2:
            out.append(Segment(ri, rec.label, 0, rec.t.size, 0.0, 0.0, "dropped", "too short: fewer than 2 samples"))
            continue
        dt = _median_dt(rec)
        flags = _flags(rec, opts, dt)
        names = list(flags)
        cls = np.full(rec.t.size, -1, dtype=np.int64)  # first reason of each sample, -1: usable
        for i, name in enumerate(names):
            cls[(cls < 0) & flags[name]] = i
        with np.errstate(invalid="ignore"):
            steps = np.diff(rec.t)
        gap = ~((steps > 0.0) & (steps <= max(opts.max_gap_s, 1.5 * dt)))
        cut = np.flatnonzero(gap | (cls[1:] != cls[:-1])) + 1
        bounds = np.concatenate(([0], cut, [rec.t.size]))
        win = max(1, round(opts.segment_s / dt))
        min_n = round(opts.min_segment_s / dt)
        for a, b in itertools.pairwise(bounds.tolist()):
            if cls[a] >= 0:
                prev = out[-1] if out else None
                reason = names[int(cls[a])]
                if prev is not None and prev.recording == ri and prev.stop == a and prev.reason.startswith(reason + ":"):
                    a = prev.start  # one stretch across a gap in time
                    out.pop()
                out.append(Segment(ri, rec.label, a, b, float(rec.t[a]), float(rec.t[b - 1]) + dt, "dropped",
                                   f"{reason}: {b - a} samples"))
                continue
            edges = [*range(a, b, win), b]
            if len(edges) > 2 and edges[-1] - edges[-2] < min_n:
                del edges[-2]  # fold a too-short tail into the window before it
            for s, e in itertools.pairwise(edges):
                t0, t1 = float(rec.t[s]), float(rec.t[e - 1]) + dt
                v_rms = float(np.sqrt(np.mean(rec.v[s:e] ** 2)))
                reason = ""
                if t1 - t0 < opts.min_segment_s - 0.5 * dt or e - s < 0.5 * min_n:
                    reason = f"too short: {t1 - t0:.2f} s < {opts.min_segment_s:g} s"
                elif not v_rms >= opts.v_min_m_s:
                    reason = f"no motion: RMS velocity {v_rms:.4f} m/s < {opts.v_min_m_s:g} m/s"
                if reason:
                    out.append(Segment(ri, rec.label, s, e, t0, t1, "dropped", reason, v_rms))
                    continue
                kept += 1
                use = "validation" if opts.holdout_every > 0 and kept % opts.holdout_every == 0 else "fit"
                out.append(Segment(ri, rec.label, s, e, t0, t1, use, "", v_rms))
    return out


# --------------------------------------------------------------------------- fit


@dataclass
class _Window:
    y: FloatArray      # filtered, decimated regressand
    a: FloatArray      # filtered, decimated regressors (except friction)
    v: FloatArray
    one: FloatArray
    v_raw: FloatArray  # raw velocity (friction regressor formed from it, then filtered)
    sos: Any
    q: int
    trim: int


def _prepare(rec: DeviceRecording, seg: Segment, opts: IdentifyOptions, dt: float) -> _Window:
    sl = slice(seg.start, seg.stop)
    t_step = np.diff(np.concatenate((rec.t[sl], [rec.t[seg.stop - 1] + dt])))
    acc = (rec.v_next[sl] - rec.v[sl]) / np.where(t_step > 0, t_step, dt)
    y = rec.f_meas[sl] + rec.u[sl]
    v = rec.v[sl]
    if np.max(np.abs(t_step - dt)) > 1e-3 * dt:
        # late ticks: a row that spans k > 1 periods is k integration steps with the command held and one
        # sample at the end (the device sim's sub-steps; a driver's lost samples). Onto a uniform grid, each
        # column at the time it describes in a one-period row's convention (the step that starts at t):
        # the velocity at the row's start, the force sensed in its last step, the mean acceleration at its
        # steps' mean time, the held command over all of them. Interpolating them all on the row's start
        # shifted the force by up to (k - 1) periods against the velocity: measured, B of a 1.5 kg / 0.5 N s/m
        # device came out 9 % low with 12 % of rows 2-4 periods long (the same 6 % seen on a loaded machine).
        t = rec.t[sl]
        t_end = t + t_step
        grid = t[0] + dt * np.arange(max(2, int((t_end[-1] - t[0]) / dt)))
        # the row holding each grid point; half a period of margin: the sim's times (ticks x dt) and the grid
        # round differently, and a grid point a few ulp before its row's start took the previous row's
        # command (B of the 1.5 kg device came out 2x its value on a real bag with 0.2 % late rows)
        held = np.clip(np.searchsorted(t, grid + 0.5 * dt, side="right") - 1, 0, t.size - 1)
        y = np.interp(grid, t_end - dt, rec.f_meas[sl]) + rec.u[sl][held]
        acc = np.interp(grid, 0.5 * (t + t_end - dt), acc)
        v = np.interp(grid, t, v)
    fs = 1.0 / dt
    if opts.cutoff_hz >= 0.5 * fs:
        raise IdentificationError(f"cutoff_hz {opts.cutoff_hz:g} Hz must be below the Nyquist rate {0.5 * fs:g} Hz")
    sos = signal.butter(opts.filter_order, opts.cutoff_hz, fs=fs, output="sos")
    q = max(1, int(fs / (4.0 * opts.cutoff_hz)))
    trim = round(opts.edge_s / dt)

    def f(x: FloatArray) -> FloatArray:
        return _decimate(signal.sosfiltfilt(sos, x), q, trim)

    return _Window(f(y), f(acc), f(v), f(np.ones(y.size)), np.array(v, dtype=np.float64), sos, q, trim)


def _decimate(x: FloatArray, q: int, trim: int) -> FloatArray:
    if x.size > 2 * trim + q:
        x = x[trim: x.size - trim]
    return x[::q]


def _friction_column(w: _Window, v_s: float) -> FloatArray:
    return _decimate(signal.sosfiltfilt(w.sos, np.tanh(w.v_raw / v_s)), w.q, w.trim)


def _design(windows: Sequence[_Window], v_s: float) -> tuple[FloatArray, FloatArray, list[int]]:
    X = np.concatenate([np.column_stack([w.a, w.v, _friction_column(w, v_s), w.one]) for w in windows])
    y = np.concatenate([w.y for w in windows])
    return X, y, [w.y.size for w in windows]


def _ols(X: FloatArray, y: FloatArray) -> tuple[FloatArray, FloatArray, float]:
    scale = np.sqrt(np.sum(X * X, axis=0))
    scale[scale == 0.0] = 1.0
    sol, *_ = np.linalg.lstsq(X / scale, y, rcond=None)
    theta = sol / scale
    r = y - X @ theta
    return theta, r, float(r @ r)


def _hac_cov(X: FloatArray, r: FloatArray, sizes: Sequence[int], lags: int) -> FloatArray:
    """Newey-West covariance of the OLS estimate, the lag sums taken within each window."""
    xtx_inv = np.linalg.inv(X.T @ X)
    g = X * r[:, None]
    S = g.T @ g
    start = 0
    for n in sizes:
        gi = g[start:start + n]
        for lag in range(1, min(lags, n - 1) + 1):
            w = 1.0 - lag / (lags + 1.0)
            c = gi[lag:].T @ gi[:-lag]
            S += w * (c + c.T)
        start += n
    return xtx_inv @ S @ xtx_inv


def simulate_velocity(v0: float, f_meas: FloatArray, u: FloatArray, dt: FloatArray | float, mass_kg: float,
                      damping_Ns_m: float, coulomb_N: float, v_smooth_m_s: float, bias_N: float) -> FloatArray:
    """V_{k+1} = V_k + dt_k (F_meas,k - b + u_k - B V_k - F_c tanh(V_k / v_s)) / M from ``v0``: the
    fitted eq. 6 driven by the recorded inputs (the device sim's semi-implicit step); returns V_1..V_n."""
    n = f_meas.size
    dts = np.broadcast_to(np.asarray(dt, dtype=np.float64), (n,))
    out = np.empty(n)
    v = float(v0)
    for k in range(n):
        acc = (f_meas[k] - bias_N + u[k] - damping_Ns_m * v - coulomb_N * math.tanh(v / v_smooth_m_s)) / mass_kg
        v = v + dts[k] * acc
        out[k] = v
    return out


def identify(recordings: Sequence[DeviceRecording], opts: IdentifyOptions = IdentifyOptions()) -> IdentificationResult:
    """Fit eq. 6 to ``recordings`` (module docstring); raises :class:`NoUsableData` when no window is usable."""
    if not recordings:
        raise IdentificationError("no recordings given")
    segments = select_segments(recordings, opts)
    fit = [s for s in segments if s.use == "fit"]
    if not fit:
        dropped: dict[str, int] = {}
        for s in segments:
            key = s.reason.split(":")[0]
            dropped[key] = dropped.get(key, 0) + 1
        detail = "; ".join(f"{s.label or f'recording {s.recording}'} {s.t0_s:.2f}-{s.t1_s:.2f} s: {s.reason}"
                           for s in segments[:8])
        total = sum(r.duration_s for r in recordings)
        raise NoUsableData(f"no usable segment in {total:.2f} s of data ({', '.join(f'{k}: {v}' for k, v in dropped.items())}"
                           f"); {detail}{' ...' if len(segments) > 8 else ''}")
    dts = [_median_dt(r) if r.t.size > 1 else 1e-3 for r in recordings]
    windows = [_prepare(recordings[s.recording], s, opts, dts[s.recording]) for s in fit]

    def rss(log_vs: float) -> float:
        X, y, _ = _design(windows, math.exp(log_vs))
        return _ols(X, y)[2]

    warnings: list[str] = []
    if opts.v_smooth_m_s is None:
        lo, hi = (math.log(b) for b in opts.v_smooth_bounds_m_s)
        res = optimize.minimize_scalar(rss, bounds=(lo, hi), method="bounded", options={"xatol": 0.02})
        v_s = float(math.exp(res.x))
        if abs(res.x - lo) < 0.05 or abs(res.x - hi) < 0.05:
            warnings.append(f"Coulomb smoothing velocity {v_s:.3g} m/s at a search bound {opts.v_smooth_bounds_m_s}")
    else:
        v_s = float(opts.v_smooth_m_s)
    X, y, sizes = _design(windows, v_s)
    n, p = X.shape
    if n <= p + 2:
        raise NoUsableData(f"{n} filtered samples for {p} parameters: record longer motion")
    theta, r, rss_v = _ols(X, y)
    cond = float(np.linalg.cond(X / np.sqrt(np.sum(X * X, axis=0))))
    if cond > 1e6:
        raise IdentificationError(f"the regressors are not independent (condition number {cond:.3g}): the motion "
                                  "does not excite acceleration, velocity and friction separately")
    cov = _hac_cov(X, r, sizes, opts.hac_lags)
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    tq = float(stats.t.ppf(0.5 + 0.5 * opts.confidence, n - p))
    estimates = {name: Estimate(name, unit, float(theta[i]), float(se[i]), float(theta[i] - tq * se[i]),
                                float(theta[i] + tq * se[i])) for i, (name, unit) in enumerate(PARAMETERS)}
    if theta[0] <= 0.0:
        warnings.append(f"identified mass {theta[0]:.3g} kg is not positive: the data do not determine it")
    for i, name in ((1, "damping"), (2, "Coulomb friction")):
        if theta[i] < 0.0:
            warnings.append(f"identified {name} {theta[i]:.3g} is negative (kept as fitted; clipped to 0 in the YAML)")
    tss = float(np.sum((y - y.mean()) ** 2))
    quality = {"r_squared": 1.0 - rss_v / tss if tss > 0 else float("nan"),
               "residual_rms_N": math.sqrt(rss_v / n), "fit_rows": int(n), "condition_number": cond,
               "fit_samples": int(sum(s.stop - s.start for s in fit)),
               "fit_duration_s": float(sum(s.t1_s - s.t0_s for s in fit))}
    validation = _validate(recordings, [s for s in segments if s.use == "validation"], estimates, v_s, dts)
    fit_data = {"y": y, "prediction": X @ theta}
    return IdentificationResult(estimates, v_s, opts.v_smooth_m_s is None, quality, validation, segments, opts,
                                warnings, fit_data)


def _validate(recordings: Sequence[DeviceRecording], held: Sequence[Segment], est: dict[str, Estimate], v_s: float,
              dts: Sequence[float]) -> dict[str, Any]:
    m, b, fc, bias = (est[k].value for k, _ in PARAMETERS)
    per: list[dict[str, Any]] = []
    traces: list[dict[str, list[float]]] = []
    if not held or m <= 0.0:
        return {"segments": [], "rmse_m_s": float("nan"), "fit_percent": float("nan"),
                "note": "no held-out segment" if not held else "mass not positive: not simulated"}
    se_sum = 0.0
    dev_sum = 0.0
    count = 0
    for s in held:
        rec = recordings[s.recording]
        sl = slice(s.start, s.stop)
        dt_k = np.diff(np.concatenate((rec.t[sl], [rec.t[s.stop - 1] + dts[s.recording]])))
        sim = simulate_velocity(float(rec.v[s.start]), rec.f_meas[sl], rec.u[sl], dt_k, m, b, fc, v_s, bias)
        meas = rec.v_next[sl]
        err = meas - sim
        dev = meas - meas.mean()
        rmse = float(np.sqrt(np.mean(err ** 2)))
        fit = float(100.0 * (1.0 - np.linalg.norm(err) / np.linalg.norm(dev))) if np.any(dev) else float("nan")
        per.append({"label": s.label, "t0_s": s.t0_s, "t1_s": s.t1_s, "rmse_m_s": rmse, "fit_percent": fit,
                    "v_rms_m_s": s.v_rms_m_s})
        if len(traces) < 4:
            step = max(1, meas.size // 400)
            traces.append({"t": (rec.t[sl][::step] - rec.t[s.start]).tolist(), "measured": meas[::step].tolist(),
                           "simulated": sim[::step].tolist()})
        se_sum += float(err @ err)
        dev_sum += float(dev @ dev)
        count += meas.size
    return {"segments": per, "rmse_m_s": math.sqrt(se_sum / count),
            "fit_percent": 100.0 * (1.0 - math.sqrt(se_sum / dev_sum)) if dev_sum > 0 else float("nan"),
            "traces": traces}


def config_overrides(result: IdentificationResult) -> dict[str, dict[str, float]]:
    """The identified model as graph-config overrides ({node: {param: value}}, ``lff-bringup --config``):
    the model-based PC's M and B (eq. 9) and the device sim's M, B, Coulomb friction and sensor bias; values
    clipped into the parameters' physical ranges (M > 0, B, F_c >= 0)."""
    m = max(result.value("mass_kg"), 1e-3)
    b = max(result.value("damping_Ns_m"), 0.0)
    fc = max(result.value("coulomb_N"), 0.0)
    return {
        "master_controller": {"passivity.model_mass": m, "passivity.model_damping": b},
        "master_device_sim": {"device.mass": m, "device.damping": b, "device.coulomb": fc,
                              "device.coulomb_v_smooth": float(min(max(result.v_smooth_m_s, 1e-6), 1.0)),
                              "sensor.bias": float(min(max(result.value("sensor_bias_N"), -50.0), 50.0))},
    }
