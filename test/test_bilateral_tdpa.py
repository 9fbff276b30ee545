"""Channel TDPA (TDPN bookkeeping, Artigas et al. 2011) of the P-Fc bilateral controller: the master side
(``bilateral.master_channel_step``), the energy counters (``lff_common.tdpn``), and the whole channel under
random delay, jitter (with and without reordering) and loss (``lff_channel.delay_line``).

Master side: F~_m = C2 F_c(t - T_b); power into the channel at the master port is F~_m V_m. Observer
W_M = E_in^S(received) - E_out^M; if the tick's output would make W_M < 0 the PC adds beta V_m with
beta = -W_next / (V_m^2 dt), and the energy is booked after the PC acted.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lff_channel.delay_line import DelayLine, DelayModel
from lff_common.tdpn import PortEnergyCounter
from lff_master.core.bilateral import master_channel_step
from lff_slave.core import SlaveController, SlaveControllerParams

DT = 1e-3
A = np.array


def _master(counter, f_c, v, *, c2=1.0, tdpa=True, beta_max=1e15, dt=DT):
    return master_channel_step(
        counter, f_c_received=A([f_c], float), v_m=A([v], float), c2=c2, tdpa=tdpa,
        beta_max_Ns_m=beta_max, dt=dt,
    )


# ------------------------------------------------------------------------------------ energy counter
def test_counter_splits_power_into_in_and_out() -> None:
    c = PortEnergyCounter(2)
    c.account(A([3.0, -2.0]), 0.5)  # axis 0: 1.5 J in; axis 1: 1 J out
    c.account(A([-1.0, 4.0]), 0.5)  # axis 0: 0.5 J out; axis 1: 2 J in
    np.testing.assert_allclose(c.e_in, [1.5, 2.0])
    np.testing.assert_allclose(c.e_out, [0.5, 1.0])
    np.testing.assert_allclose(c.observer(), [-0.5, -1.0])  # nothing received yet


@pytest.mark.parametrize(
    "received, expected",
    [
        ([[0.2], [0.5], [0.3]], 0.5),  # a stale (reordered) smaller sample never lowers E_in remote
        ([[0.2], [np.nan]], 0.2),  # non-finite samples are ignored
        ([[0.2], [np.inf]], 0.2),
        ([[0.2], [1.0, 2.0]], 0.2),  # wrong shape ignored
        ([[-5.0]], 0.0),  # a negative "energy" cannot lower it below its start
    ],
)
def test_counter_receive_keeps_the_maximum(received, expected) -> None:
    c = PortEnergyCounter(1)
    for r in received:
        c.receive(A(r, float))
    assert c.e_in_remote[0] == expected
    assert c.observer()[0] == expected


def test_counter_reset() -> None:
    c = PortEnergyCounter(1)
    c.receive(A([1.0]))
    c.account(A([2.0]), 1.0)
    c.reset()
    assert c.e_in[0] == c.e_out[0] == c.e_in_remote[0] == 0.0


# -------------------------------------------------------------------------------------- master side
@pytest.mark.parametrize(
    "w0, f_c, v, c2, f_m_expected, beta_expected",
    [
        # budget W = 0.01 J, F_c = -20 N, V = 0.5: output 20 * 0.5 * 1e-3 = 0.01 J = W -> no PC
        (0.01, -20.0, 0.5, 1.0, -20.0, 0.0),
        # W = 0.004 J: W_next = -0.006 -> beta = 0.006 / (0.25 * 1e-3) = 24; F~_m = -20 + 24 * 0.5 = -8
        (0.004, -20.0, 0.5, 1.0, -8.0, 24.0),
        # C2 = 2.4: F~_m = 2.4 * (-5) = -12, output 12 * 0.5 * 1e-3 = 6e-3 J, W = 1e-3 ->
        #   beta = 5e-3 / 0.25e-3 = 20, F~_m = -12 + 10 = -2
        (0.001, -5.0, 0.5, 2.4, -2.0, 20.0),
        # the port takes energy in (F~_m V_m > 0): no PC even with W = 0
        (0.0, 20.0, 0.5, 1.0, 20.0, 0.0),
        # V = 0: no power, no PC
        (0.0, -20.0, 0.0, 1.0, -20.0, 0.0),
    ],
)
def test_master_pc_hand(w0, f_c, v, c2, f_m_expected, beta_expected) -> None:
    c = PortEnergyCounter(1)
    c.receive(A([w0]))
    f_m, beta = _master(c, f_c, v, c2=c2)
    assert f_m[0] == pytest.approx(f_m_expected, rel=1e-12, abs=1e-12)
    assert beta[0] == pytest.approx(beta_expected, rel=1e-12, abs=1e-12)
    assert c.observer()[0] >= -1e-15  # W_M after the PC
    if beta_expected > 0.0:
        assert c.observer()[0] == pytest.approx(0.0, abs=1e-15)  # the PC dissipates exactly the excess


def test_master_without_tdpa_is_plain_force_feedback() -> None:
    c = PortEnergyCounter(1)
    f_m, beta = _master(c, -20.0, 0.5, c2=2.4, tdpa=False)
    assert f_m[0] == pytest.approx(-48.0) and beta[0] == 0.0
    assert c.observer()[0] == pytest.approx(-48.0 * 0.5 * DT)  # observed (and left) active


def test_master_beta_cap_and_no_floor() -> None:
    c = PortEnergyCounter(1)
    # W = 0, F_c = -20, V = 0.5: needs beta 40; cap 10 -> F~_m = -15, W = -7.5e-3 J
    f_m, beta = _master(c, -20.0, 0.5, beta_max=10.0)
    assert beta[0] == 10.0 and f_m[0] == pytest.approx(-15.0)
    assert c.observer()[0] == pytest.approx(-7.5e-3)
    c = PortEnergyCounter(1)
    # no velocity floor: V = 1e-4, out 2e-6 J with W = 0 -> beta = 2e-6 / (1e-8 * 1e-3) = 2e5, F~_m = -20 + 20 = 0:
    # the PC force beta V equals |F~_m| at most, and W_M stays exactly 0 however slow the motion
    f_m, beta = _master(c, -20.0, 1e-4)
    assert beta[0] == pytest.approx(2e5) and f_m[0] == pytest.approx(0.0, abs=1e-9)
    assert c.observer()[0] == pytest.approx(0.0, abs=1e-15)


def test_master_pc_does_not_damp_while_the_port_absorbs_energy() -> None:
    c = PortEnergyCounter(1)
    _master(c, -100.0, 1e-4, beta_max=1e3)  # slow output tick, beta capped: W_M ends at -9.99e-6 J
    assert c.observer()[0] < 0.0
    _, beta = _master(c, 10.0, 0.1, beta_max=1e3)  # F~_m V_m = +1 W: the port is absorbing
    assert beta[0] == 0.0


# ------------------------------------------------------------- hypothesis: the channel stays passive
FORCE = st.floats(-500.0, 500.0)
V_OK = st.one_of(st.just(0.0), st.floats(1e-3, 5.0), st.floats(-5.0, -1e-3))
POS = st.floats(-1.0, 1.0)

DELAYS = st.builds(
    DelayModel,
    delay_s=st.floats(0.0, 0.05),
    jitter_s=st.one_of(st.just(0.0), st.floats(0.0, 0.02)),
    reorder=st.booleans(),
    loss=st.one_of(st.just(0.0), st.floats(0.0, 0.5), st.just(1.0)),
)


def _run_channel(ticks, fwd_model, bwd_model, c2, e0, seed) -> tuple[int, int]:
    """Master PC + delay lines + slave PC, tick by tick, asserting the TDPN invariants at every tick.
    Returns (ticks with master PC active, ticks with slave PC limiting)."""
    master = PortEnergyCounter(1)
    slave = SlaveController(1)
    sparams = SlaveControllerParams(kp_N_m=2500.0, kd_Ns_m=40.0, tdpa=True, e0_J=e0, force_limit_N=200.0)
    fwd: DelayLine[np.ndarray] = DelayLine(fwd_model, seed=seed)
    bwd: DelayLine[tuple[np.ndarray, np.ndarray]] = DelayLine(bwd_model, seed=seed + 1)
    f_c_rx = A([0.0])
    master_active = slave_limited = 0
    for k, (f_noise, v_m, x_cmd, x_s, v_cmd, v_s) in enumerate(ticks):
        t = k * DT
        # master tick: newest slave data (every delivered packet is offered: reordering included)
        for pkt in bwd.pop_ready(t):
            f_c_pkt, e_in_s = pkt.payload
            master.receive(e_in_s)
            f_c_rx = f_c_pkt
        f_c_used = f_c_rx + f_noise  # any force: the PC must cope with whatever arrives
        _, beta = _master(master, float(f_c_used[0]), v_m, c2=c2)
        master_active += int(beta[0] > 0.0)
        assert master.observer()[0] >= -1e-9, "W_M after the PC"
        fwd.push(t, master.e_in.copy())
        # slave tick
        for pkt in fwd.pop_ready(t):
            slave.energy.receive(pkt.payload)
        ss = slave.step(sparams, x_cmd=A([x_cmd]), v_cmd=A([v_cmd]), x_s=A([x_s]), v_s=A([v_s]), dt=DT)
        slave_limited += int(ss.limited[0])
        bwd.push(t, (ss.f_c.copy(), slave.energy.e_in.copy()))
        # the slave's output never exceeds what it received plus the initial budget ...
        assert slave.energy.e_out[0] <= slave.energy.e_in_remote[0] + e0 + 1e-9
        # ... and what it received is never more than the master has actually put in so far (causality,
        # no stale or reordered sample inflates it), so E_out^S <= E_in^M(now) + E0 holds end to end
        assert slave.energy.e_in_remote[0] <= master.e_in[0] + 1e-15
        assert master.e_in_remote[0] <= slave.energy.e_in[0] + 1e-15
        assert ss.w_s[0] >= -1e-9
        assert abs(ss.f_c[0]) <= sparams.force_limit_N
    # the channel as a whole: out <= in + E0 (the two observers summed)
    total_in = master.e_in[0] + slave.energy.e_in[0] + e0
    total_out = master.e_out[0] + slave.energy.e_out[0]
    assert total_out <= total_in + 1e-9
    return master_active, slave_limited


@settings(max_examples=200, deadline=None)
@given(
    ticks=st.lists(st.tuples(FORCE, V_OK, POS, POS, V_OK, V_OK), min_size=1, max_size=150),
    fwd_model=DELAYS,
    bwd_model=DELAYS,
    c2=st.floats(0.0, 3.0),
    e0=st.floats(0.0, 0.1),
    seed=st.integers(0, 2**16),
)
def test_channel_tdpa_passive_under_delay_jitter_loss(ticks, fwd_model, bwd_model, c2, e0, seed) -> None:
    """The master observer after its PC, W_M, stays >= 0 and the slave never puts out more than it received
    (E_out^S <= E_in^M(received) + E0), at every tick, for random forces, velocities and channels."""
    _run_channel(ticks, fwd_model, bwd_model, c2, e0, seed)


@pytest.mark.parametrize(
    "model",
    [
        DelayModel(delay_s=0.015),
        DelayModel(delay_s=0.015, jitter_s=0.005, reorder=False),
        DelayModel(delay_s=0.015, jitter_s=0.005, reorder=True),
        DelayModel(delay_s=0.015, jitter_s=0.005, reorder=True, loss=0.3),
        DelayModel(delay_s=0.01, profile=((0.0, 0.0), (0.5, 0.04)), spike_period_s=0.2, spike_duration_s=0.02,
                   spike_delay_s=0.05),
    ],
)
def test_channel_tdpa_deterministic_run_exercises_both_pcs(model: DelayModel) -> None:
    """A fixed pseudo-random run long enough that both PCs act (the property above is not vacuous)."""
    rng = np.random.default_rng(7)
    n = 1000
    ticks = list(
        zip(
            rng.uniform(-200, 200, n), rng.uniform(-2, 2, n), rng.uniform(-0.2, 0.2, n),
            rng.uniform(-0.2, 0.2, n), rng.uniform(-2, 2, n), rng.uniform(-2, 2, n),
        )
    )
    master_active, slave_limited = _run_channel(ticks, model, model, 1.0, 0.05, 3)
    assert master_active > 0
    assert slave_limited > 0


@settings(max_examples=30, deadline=None)
@given(
    ticks=st.lists(st.tuples(FORCE, st.floats(-5.0, 5.0)), min_size=1, max_size=80),
    beta_max=st.floats(0.0, 100.0),
)
def test_master_beta_bounds_and_direction(ticks, beta_max) -> None:
    """beta in [0, beta_max]; the PC force beta V_m opposes the motion (it only dissipates)."""
    c = PortEnergyCounter(1)
    c.receive(A([0.01]))
    for f_c, v in ticks:
        f_m, beta = _master(c, f_c, v, beta_max=beta_max)
        assert 0.0 <= beta[0] <= beta_max
        assert (f_m[0] - f_c) * v >= 0.0  # beta V^2 >= 0: the added force takes energy from the device


def test_a_bogus_energy_sample_is_rejected_and_keeps_the_pc_on() -> None:
    # E_in^S can grow at most max_power_W * elapsed: 1e308 J after 1 ms is a corrupted packet
    counter = PortEnergyCounter(1)
    counter.receive(np.array([0.5]), now_s=1.0, max_power_W=1e4)
    assert counter.e_in_remote[0] == 0.5
    counter.receive(np.array([1e308]), now_s=1.001, max_power_W=1e4)
    assert counter.e_in_remote[0] == 0.5 and counter.rejected == 1
    # the PC still limits the master's output to what W_M holds (0.5 J)
    f_m, beta = master_channel_step(counter, f_c_received=np.array([-100.0]), v_m=np.array([1.0]), c2=1.0,
                                    tdpa=True, beta_max_Ns_m=1e6, dt=0.01)
    # out energy without PC: 100 N * 1 m/s * 0.01 s = 1 J > 0.5 J -> beta = 0.5 J / (1 * 0.01) = 50 N s/m
    assert beta[0] == pytest.approx(50.0)
    assert counter.observer()[0] == pytest.approx(0.0, abs=1e-12)
