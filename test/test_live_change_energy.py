"""A live parameter change that steps alpha (alpha_max, schedule) must not inject energy into the gain
port: the controller slews alpha (``gain.alpha_rate_max``) and the model-based PC sees the ramp as
alpha_dot (eq. 9), so the perceived 2-port (eq. 7-8) stays passive; without a PC the same ramp is active."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from lff_bringup.offline.metrics import max_drawdown, perceived_port_dissipation
from lff_master.core import GainScheduleParams, MasterController, MasterInputs, MasterParams, PassivityParams

M, B = 4.0, 2.0  # the device's true inertia and damping = the controller's model here


def _run(method: str, rate: float) -> tuple[float, float]:
    """Step alpha_max 1.4 -> 0 at t = 0.1 s while the handle moves at 0.2 m/s; returns
    (perceived-port violation [J], peak |alpha_dot| [1/s])."""
    dt = 1e-3
    params = MasterParams(
        schedule=GainScheduleParams(kind="constant", alpha_max=1.4),
        passivity=PassivityParams(method=method, model_mass_kg=M, model_damping_Ns_m=B),
        channel_tdpa=False, alpha_rate_max_per_s=rate,
    )
    ctrl = MasterController(1, dt)
    v = np.array([0.2])
    alphas, alpha_dots, gammas = [], [], []
    for k in range(300):
        if k == 100:  # the live change, applied at a tick boundary as a new snapshot
            params = replace(params, schedule=replace(params.schedule, alpha_max=0.0))
        step = ctrl.step(params, MasterInputs(np.array([5.0]), v, np.zeros(1), np.zeros(1), np.zeros(1)))
        alphas.append(step.alpha[0])
        alpha_dots.append(step.alpha_dot[0])
        gammas.append(step.gamma[0])
    a, ad, g = (np.array(x) for x in (alphas, alpha_dots, gammas))
    vv = np.full_like(a, v[0])
    diss = perceived_port_dissipation(vv, a, ad, g, M, B, np.zeros_like(a), dt)
    return max_drawdown(diss), float(np.max(np.abs(ad)))


@pytest.mark.parametrize("rate", [50.0, 500.0])
def test_model_based_pc_sees_the_slewed_step(rate: float) -> None:
    violation, peak_rate = _run("model_based", rate)
    assert peak_rate == pytest.approx(rate)  # the step became a ramp of the configured rate
    assert violation <= 1e-12


def test_the_same_step_without_pc_is_active() -> None:
    # eq. 8: -M alpha_dot / (2 (1 + alpha)) = 4 * 500 / (2 * 2.4) = 417 N s/m >> B = 2: energy is created
    violation, _ = _run("none", 500.0)
    assert violation > 1e-3
