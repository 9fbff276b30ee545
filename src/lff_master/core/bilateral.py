"""Master side of the delayed bilateral controller (position-computed force, P-Fc) with channel TDPA.

The slave sends back its coupling force F_c; the master renders F~_m = C2 F_c(t - T_b) (C2: the paper's
environmental force feedback gain, eq. 2). With the channel TDPA on, an impedance-type passivity
controller adds a damping beta V_m whenever this tick's output would take the master-side observer
W_M = E_in^S(received) - E_out^M below zero, and the master's energy is booked after the PC has acted (TDPN, see
``lff_common.tdpn``).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from lff_common.jit import kernel
from lff_common.tdpn import PortEnergyCounter, energy_account

__all__ = ["master_channel_step", "master_channel_kernel"]

FloatArray = NDArray[np.float64]


@kernel
def master_channel_kernel(
    e_in: FloatArray, e_out: FloatArray, e_in_remote: FloatArray, f_c_received: FloatArray, v_m: FloatArray,
    c2: float, tdpa: bool, beta_max_Ns_m: float, dt: float, f_m: FloatArray, beta: FloatArray,
) -> None:
    """F~_m = C2 F_c(t - T_b) with the master-side channel PC; writes F~_m [N] and beta [N s/m] into
    ``f_m`` and ``beta`` and books the port power F~_m V_m into the counter arrays ``e_in``/``e_out``
    (in place; ``e_in_remote`` is the received E_in^S)."""
    for i in range(v_m.shape[0]):
        f = c2 * f_c_received[i]
        v = v_m[i]
        b = 0.0
        if tdpa:
            # the PC only limits energy leaving the channel: this tick's output may use what W_M still holds
            # (never less than 0: a deficit left by the beta cap is not chased while the port absorbs energy,
            # since damping then books into E_in and cannot repay E_out)
            out_step = max(-f * v, 0.0) * dt
            excess = out_step - max(e_in_remote[i] - e_out[i], 0.0)
            if excess > 0.0:
                # no velocity floor: excess <= |F~_m V| dt, so the PC force beta V = excess / (V dt) never
                # exceeds |F~_m| however small V is (excess > 0 implies V != 0); a floor would leave energy
                # unpaid (W_M < 0) near velocity reversals. V^2 dt can underflow to 0 for |V| < 1e-154:
                # the required beta is then beyond any cap.
                denom = v * v * dt
                b = min(excess / denom, beta_max_Ns_m) if denom > 0.0 else beta_max_Ns_m
            f = f + b * v
        f_m[i] = f
        beta[i] = b
    p = np.empty(v_m.shape[0])
    for i in range(v_m.shape[0]):
        p[i] = f_m[i] * v_m[i]
    energy_account(e_in, e_out, p, dt)


def master_channel_step(
    counter: PortEnergyCounter,
    *,
    f_c_received: FloatArray,
    v_m: FloatArray,
    c2: float,
    tdpa: bool,
    beta_max_Ns_m: float,
    dt: float,
) -> tuple[FloatArray, FloatArray]:
    """Returns (F~_m [N], beta [N s/m]); books the port energy in ``counter`` (:func:`master_channel_kernel`).

    Power into the channel at the master port is F~_m V_m (the device moves against F~_m).
    """
    n = counter.e_in.shape[0]
    f_c = np.ascontiguousarray(np.broadcast_to(np.asarray(f_c_received, dtype=np.float64), (n,)))
    v = np.ascontiguousarray(np.broadcast_to(np.asarray(v_m, dtype=np.float64), (n,)))
    f_m, beta = np.empty(n), np.empty(n)
    master_channel_kernel(counter.e_in, counter.e_out, counter.e_in_remote, f_c, v, float(c2), bool(tdpa),
                          float(beta_max_Ns_m), float(dt), f_m, beta)
    return f_m, beta
