"""Identification of the device model (eq. 6) on synthetic data with known parameters; ROS-free.

Two sources: an independent integration of eq. 6 written here (a multi-sine force input, no lff code in
the loop), and the offline lockstep of the real core (closed loop: the controller's command and the
scripted operator, with sensor noise and bias). Bad data must fail with the reason."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lff_bringup.tuning.identify import (
    DeviceRecording,
    IdentificationError,
    IdentifyOptions,
    NoUsableData,
    config_overrides,
    identify,
    select_segments,
    simulate_velocity,
)

DEVICES = [  # M [kg], B [N s/m], F_c [N]
    (4.0, 2.0, 2.0),
    (8.0, 4.0, 3.0),
    (1.5, 0.5, 1.0),
    (0.6, 8.0, 0.3),
]


def _synthetic(mass: float, damping: float, coulomb: float, *, bias: float = 0.5, noise: float = 0.2,
               v_s: float = 0.005, duration_s: float = 40.0, seed: int = 3) -> DeviceRecording:
    """Eq. 6 driven by a PD pull to a multi-sine target plus an actuator multi-sine; the sensor adds bias
    and white noise (one step = one row, as in :class:`DeviceRecording`)."""
    rng = np.random.default_rng(seed)
    dt = 1e-3
    n = int(duration_s / dt)
    t = np.arange(n) * dt
    target = 0.08 * np.sin(2 * np.pi * 0.3 * t) + 0.04 * np.sin(2 * np.pi * 0.9 * t + 1.0) + 0.02 * np.sin(2 * np.pi * 2.1 * t)
    u = 1.5 * np.sin(2 * np.pi * 0.5 * t + 0.3) + 0.8 * np.sin(2 * np.pi * 1.7 * t)
    v = np.zeros(n + 1)
    x = 0.0
    f_true = np.zeros(n)
    for k in range(n):
        f_h = 200.0 * (target[k] - x) - 2.0 * v[k]  # the hand's force on the handle
        a = (f_h + u[k] - damping * v[k] - coulomb * math.tanh(v[k] / v_s)) / mass
        f_true[k] = f_h
        v[k + 1] = v[k] + a * dt
        x += v[k + 1] * dt
    f_meas = f_true + bias + rng.normal(0.0, noise, n)
    return DeviceRecording(t, v[:-1], v[1:], u, f_meas, label="synthetic")


@pytest.mark.parametrize("device", DEVICES, ids=lambda d: f"M{d[0]}-B{d[1]}-Fc{d[2]}")
def test_synthetic_device_recovered(device: tuple[float, float, float]) -> None:
    mass, damping, coulomb = device
    res = identify([_synthetic(mass, damping, coulomb)])
    est = res.estimates
    assert est["mass_kg"].value == pytest.approx(mass, rel=0.02)
    assert est["damping_Ns_m"].value == pytest.approx(damping, rel=0.05)
    assert est["coulomb_N"].value == pytest.approx(coulomb, rel=0.10)
    assert est["sensor_bias_N"].value == pytest.approx(0.5, abs=0.05)
    for name, truth in (("mass_kg", mass), ("damping_Ns_m", damping), ("coulomb_N", coulomb), ("sensor_bias_N", 0.5)):
        e = est[name]
        assert e.ci_low < e.value < e.ci_high
        # the interval is honest: it holds the truth (a 95 % interval; slack of one half-width for 16 checks)
        half = e.ci_high - e.value
        assert e.ci_low - half <= truth <= e.ci_high + half, (name, truth, e)
    assert res.quality["r_squared"] > 0.99
    assert res.validation["fit_percent"] > 95.0
    assert res.validation["segments"], res.validation
    assert any(s.use == "validation" for s in res.segments) and any(s.use == "fit" for s in res.segments)


def _synthetic_late(mass: float, damping: float, coulomb: float, *, late: float, kmax: int = 4, bias: float = 0.5,
                    noise: float = 0.2, v_s: float = 0.005, duration_s: float = 40.0, seed: int = 3,
                    u_noise: float = 0.5, t_start_ticks: int = 6029) -> DeviceRecording:
    """:func:`_synthetic` as the device sim records it when its ticks are late: a fraction ``late`` of the
    rows spans 2..``kmax`` periods, integrated in one-period sub-steps with the command held and one
    sample at the end (the force of the last sub-step), as ``master_device_sim`` does after skipped
    timer periods. As on the graph, the command changes from tick to tick (``u_noise``: a controller's
    command carries the sensor noise) and the times are the sim's ticks x dt from a start well into the
    run (``t_start_ticks``)."""
    rng = np.random.default_rng(seed)
    dt = 1e-3
    n = int(duration_s / dt)
    t = (t_start_ticks + np.arange(n)) * dt
    target = 0.08 * np.sin(2 * np.pi * 0.3 * t) + 0.04 * np.sin(2 * np.pi * 0.9 * t + 1.0) + 0.02 * np.sin(2 * np.pi * 2.1 * t)
    u_in = 1.5 * np.sin(2 * np.pi * 0.5 * t + 0.3) + 0.8 * np.sin(2 * np.pi * 1.7 * t)
    rows: list[tuple[float, float, float, float, float]] = []
    v = x = f_h = 0.0
    k = 0
    while k < n:
        span = min(int(rng.integers(2, kmax + 1)) if rng.random() < late else 1, n - k)
        t0, v0, u = t[k], v, u_in[k] + rng.normal(0.0, u_noise)
        for j in range(span):
            f_h = 200.0 * (target[k + j] - x) - 2.0 * v
            v += (f_h + u - damping * v - coulomb * math.tanh(v / v_s)) / mass * dt
            x += v * dt
        rows.append((t0, v0, v, u, f_h + bias + rng.normal(0.0, noise)))
        k += span
    c = np.array(rows).T
    return DeviceRecording(c[0], c[1], c[2], c[3], c[4], label="late ticks")


@pytest.mark.parametrize("late", [0.002, 0.12, 0.3])
@pytest.mark.parametrize("device", DEVICES, ids=lambda d: f"M{d[0]}-B{d[1]}-Fc{d[2]}")
def test_late_ticks_do_not_bias_the_fit(device: tuple[float, float, float], late: float) -> None:
    """Rows that span several periods (a loaded machine: 12 % of the sim's ticks late, seen in CI) are put
    on the uniform grid column by column at the times they describe; before, B of the 1.5 kg device came
    out 9 % low at 12 % late rows and 14 % low at 30 %. 0.2 %: a quiet graph's few late rows (the grid
    rounding that once took the previous row's command is caught by test_the_grid_keeps_each_rows_command;
    this fit did not show it)."""
    mass, damping, coulomb = device
    rec = _synthetic_late(mass, damping, coulomb, late=late)
    assert np.mean(np.diff(rec.t) > 1.5e-3) > 0.5 * late  # the recording really has long rows
    est = identify([rec]).estimates
    assert est["mass_kg"].value == pytest.approx(mass, rel=0.02)
    assert est["damping_Ns_m"].value == pytest.approx(damping, rel=0.05)
    assert est["coulomb_N"].value == pytest.approx(coulomb, rel=0.10)
    assert est["sensor_bias_N"].value == pytest.approx(0.5, abs=0.05)


@pytest.mark.parametrize("start_tick", [0, 5874, 12039])
def test_the_grid_keeps_each_rows_command(start_tick: int) -> None:
    """The uniform grid of a window with one 2-period row (the rest one period) holds, away from that row,
    exactly the rows' F_meas + u: every grid point takes its own row's command. The sim's times are ticks x dt
    and the grid t0 + i dt rounds differently: a grid point a few ulp before its row's start took the previous
    row's command (13 % of a real bag's rows, the light device's B then 2x its value)."""
    from scipy import signal

    from lff_bringup.tuning.identify import Segment, _decimate, _prepare

    rng = np.random.default_rng(7)
    dt, n = 1e-3, 4000
    ticks = start_tick + np.arange(n)
    ticks[-1] += 1  # row n - 2 spans two periods: the grid path is taken
    t = ticks * dt
    v = 0.1 * np.sin(2 * np.pi * 0.7 * t)
    u = rng.normal(0.0, 0.5, n)  # a command that changes every tick
    f = rng.normal(0.0, 0.2, n)
    rec = DeviceRecording(t, v, np.roll(v, -1), u, f, label="grid")
    opts = IdentifyOptions()
    w = _prepare(rec, Segment(0, "grid", 0, n, float(t[0]), float(t[-1]), "fit"), opts, dt)
    want = _decimate(signal.sosfiltfilt(w.sos, f + u), w.q, w.trim)
    half = want.size // 2  # far from the long row at the end (the filter's reach is a few 0.1 s)
    np.testing.assert_allclose(w.y[:half], want[:half], rtol=0.0, atol=1e-6)
    np.testing.assert_allclose(w.v_raw[: n - 2], v[: n - 2], rtol=0.0, atol=1e-9)


def test_noise_widens_the_interval() -> None:
    quiet = identify([_synthetic(4.0, 2.0, 2.0, noise=0.05)]).estimates["damping_Ns_m"]
    noisy = identify([_synthetic(4.0, 2.0, 2.0, noise=1.0)]).estimates["damping_Ns_m"]
    assert noisy.ci_high - noisy.ci_low > 3.0 * (quiet.ci_high - quiet.ci_low)


@pytest.mark.parametrize("device", DEVICES[:3], ids=lambda d: f"M{d[0]}-B{d[1]}")
def test_lockstep_closed_loop_recovered(device: tuple[float, float, float]) -> None:
    """The real core in the loop (logistic alpha, TDPA, delayed contact): contact windows are dropped and
    the free-motion windows identify the device the sim ran."""
    from lff_bringup.config import resolve_graph
    from lff_bringup.offline.lockstep import run_lockstep

    mass, damping, coulomb = device
    values = resolve_graph({"master_device_sim": {"device.mass": mass, "device.damping": damping,
                                                  "device.coulomb": coulomb, "sensor.noise_std": 0.2,
                                                  "sensor.bias": -0.4}})
    s = run_lockstep(values).series
    rec = DeviceRecording.from_ticks(s["t"], s["f_h"], s["v_m"], s["force_command"], f_e=s["f_e_received"],
                                     u_limit_N=60.0, f_limit_N=100.0, label="lockstep")
    res = identify([rec])
    assert res.value("mass_kg") == pytest.approx(mass, rel=0.05)
    assert res.value("damping_Ns_m") == pytest.approx(damping, rel=0.05)
    assert res.value("coulomb_N") == pytest.approx(coulomb, rel=0.15)
    assert res.value("sensor_bias_N") == pytest.approx(-0.4, abs=0.05)
    reasons = [seg.reason for seg in res.segments if seg.use == "dropped"]
    assert reasons and all(r.startswith("contact") for r in reasons), reasons
    over = config_overrides(res)
    assert over["master_controller"]["passivity.model_mass"] == pytest.approx(mass, rel=0.05)
    assert over["master_device_sim"]["device.coulomb"] == pytest.approx(coulomb, rel=0.15)


def test_simulate_velocity_matches_the_model() -> None:
    rec = _synthetic(2.0, 1.0, 0.5, noise=0.0, bias=0.0, duration_s=3.0)
    sim = simulate_velocity(float(rec.v[0]), rec.f_meas, rec.u, 1e-3, 2.0, 1.0, 0.5, 0.005, 0.0)
    np.testing.assert_allclose(sim, rec.v_next, rtol=0, atol=1e-12)
    wrong = simulate_velocity(float(rec.v[0]), rec.f_meas, rec.u, 1e-3, 3.0, 1.0, 0.5, 0.005, 0.0)
    assert np.max(np.abs(wrong - rec.v_next)) > 1e-3


def test_segments_report_why_they_were_dropped() -> None:
    rec = _synthetic(4.0, 2.0, 2.0, duration_s=20.0)
    v, v_next, f, u = rec.v.copy(), rec.v_next.copy(), rec.f_meas.copy(), rec.u.copy()
    f[1000] = np.nan                            # t = 1.0 s: non-finite
    u[3000:3010] = 60.0                         # 3.0 s: saturated command
    f_e = np.zeros_like(f)
    f_e[5200:5300] = 8.0                        # 5.2 s: contact (dilated by 0.1 s)
    v[11000:16000] = 0.0                        # 11-16 s: no motion
    v_next[11000:16000] = 0.0
    bad = DeviceRecording(rec.t, v, v_next, u, f, f_e=f_e, u_limit_N=60.0, f_limit_N=100.0, label="bad")
    segs = select_segments([bad], IdentifyOptions(segment_s=2.0))
    dropped = [(s.reason.split(":")[0], s.start, s.stop) for s in segs if s.use == "dropped"]
    assert ("non-finite", 1000, 1001) in dropped
    assert ("saturation", 3000, 3010) in dropped
    assert ("contact", 5100, 5400) in dropped
    assert any(r == "no motion" and a >= 11000 and b <= 16000 for r, a, b in dropped), dropped
    # segments tile the recording in order, and the flagged samples are in no used segment
    assert [s.start for s in segs[1:]] == [s.stop for s in segs[:-1]] and segs[-1].stop == rec.t.size
    used = np.zeros(rec.t.size, dtype=bool)
    for s in segs:
        if s.use != "dropped":
            used[s.start:s.stop] = True
    assert not used[[1000, 3005, 5250, 13000]].any() and used.sum() > 10_000
    res = identify([bad])
    assert res.value("mass_kg") == pytest.approx(4.0, rel=0.05)


def test_no_motion_is_a_clear_error() -> None:
    n = 5000
    t = np.arange(n) * 1e-3
    z = np.zeros(n)
    rest = DeviceRecording(t, z, z, z, np.full(n, 0.3), label="rest")
    with pytest.raises(NoUsableData, match="no motion"):
        identify([rest])


def test_too_short_and_nan_are_clear_errors() -> None:
    rec = _synthetic(4.0, 2.0, 2.0, duration_s=0.5)
    with pytest.raises(NoUsableData, match="too short"):
        identify([rec])
    full = _synthetic(4.0, 2.0, 2.0, duration_s=4.0)
    nan = DeviceRecording(full.t, full.v, full.v_next, np.full(full.u.size, np.nan), full.f_meas, label="nan")
    with pytest.raises(NoUsableData, match="non-finite"):
        identify([nan])
    with pytest.raises(IdentificationError, match="shape"):
        DeviceRecording(full.t, full.v[:-1], full.v_next, full.u, full.f_meas)
    with pytest.raises(IdentificationError, match="no recordings"):
        identify([])


def test_fixed_smoothing_velocity_is_used() -> None:
    res = identify([_synthetic(4.0, 2.0, 2.0)], IdentifyOptions(v_smooth_m_s=0.005))
    assert res.v_smooth_m_s == 0.005 and not res.v_smooth_fitted
    free = identify([_synthetic(4.0, 2.0, 2.0)])
    assert free.v_smooth_fitted and free.v_smooth_m_s == pytest.approx(0.005, rel=0.5)
    d = free.to_dict()
    assert set(d["estimates"]) == {"mass_kg", "damping_Ns_m", "coulomb_N", "sensor_bias_N"}
    assert d["segments"]["fit"] >= 1
