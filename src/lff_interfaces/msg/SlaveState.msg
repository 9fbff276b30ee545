# Diagnostics of the slave controller, one sample per control tick. Arrays: one entry per DoF.
std_msgs/Header header
uint64 seq
string mode                # sim or hardware
float64[] x_cmd            # delayed master position received [m]
float64[] x_ref            # passivity-limited position reference [m]
float64[] position         # slave position x_s [m]
float64[] velocity         # slave velocity V_s [m/s]
float64[] f_c              # coupling force commanded to the slave [N]
float64[] f_e              # measured environment force F_e [N]
float64[] e_obs_channel    # slave-side channel TDPA observer W_S [J]
bool[] pc_active           # slave-side passivity controller limited the step
