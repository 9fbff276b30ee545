"""Master side of the delayed bilateral controller (position-computed force, P-Fc) with channel TDPA.

The slave sends back its coupling force F_c; the master renders F~_m = C2 F_c(t - T_b) (C2: the paper's
environmental force feedback gain, eq. 2). With the channel TDPA on, an impedance-type passivity
controller adds a damping beta V_m whenever this tick's output would take the master-side observer
W_M = E_in^S(received) - E_out^M below zero, and the master's energy is booked after the PC has acted (TDPN, see
``lff_channel.tdpn``).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from lff_channel.tdpn import PortEnergyCounter

__all__ = ["master_channel_step"]

FloatArray = NDArray[np.float64]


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
    """Returns (F~_m [N], beta [N s/m]); books the port energy in ``counter``.

    Power into the channel at the master port is F~_m V_m (the device moves against F~_m).
    """
    f_m = c2 * np.asarray(f_c_received, dtype=np.float64)
    if tdpa:
        # the PC only limits energy leaving the channel: this tick's output may use what W_M still holds
        # (never less than 0: a deficit left by the beta cap is not chased while the port absorbs energy,
        # since damping then books into E_in and cannot repay E_out)
        out_step = np.maximum(-f_m * v_m, 0.0) * dt
        excess = out_step - np.maximum(counter.observer(), 0.0)
        # no velocity floor: excess <= |F~_m V| dt, so the PC force beta V = excess / (V dt) never exceeds
        # |F~_m| however small V is (V = 0 means no output, excess <= 0, no PC); a floor would leave energy
        # unpaid (W_M < 0) near velocity reversals
        v2 = v_m * v_m
        beta = np.minimum(np.maximum(excess, 0.0) / (np.where(v2 > 0.0, v2, 1.0) * dt), beta_max_Ns_m)
        f_m = f_m + beta * v_m
    else:
        beta = np.zeros(f_m.shape)
    counter.account(f_m * v_m, dt)
    return f_m, beta
