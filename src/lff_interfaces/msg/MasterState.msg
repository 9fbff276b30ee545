# Diagnostics of the master-side controller, one sample per control tick. Arrays: one entry per DoF.
std_msgs/Header header
uint64 seq                 # controller tick counter
string state               # safety state: waiting, ready, active, fault, estop, stopping
string gain_schedule       # none, constant, linear, logistic
string passivity_method    # none, full, model_based, tdpa
float64[] alpha            # local force feedback gain alpha(F_e) [1] (paper eq. 3)
float64[] alpha_dot        # d alpha / dt [1/s] (used by eq. 9)
float64[] gamma            # gain-port damping injected [N s/m] (eq. 5, 9 or 11)
float64[] p_obs            # observed gain-port power F_h V_m - F~_m V_m [W] (eq. 10)
float64[] e_obs_gain       # gain-port observed energy, passivated [J]
float64[] e_obs_channel    # master-side channel TDPA observer W_M [J]
float64[] beta             # master-side channel passivity controller damping [N s/m]
float64[] f_h              # conditioned handle force F_h [N]
float64[] f_e              # received (delayed) environment force F_e [N]
float64[] f_m              # received coupling force times C2, F~_m [N]
float64[] force_command    # actuator command alpha F_h - F~_m - gamma V_m [N]
float64[] position         # master position x_m [m]
float64[] velocity         # master velocity V_m [m/s]
bool[] pc_active           # gain-port passivity controller acted this tick
uint64 rejected_samples    # input samples rejected so far (NaN/Inf, out of range, stale, wrong frame)
string fault_reason        # why the controller is in fault or fading, empty when active
