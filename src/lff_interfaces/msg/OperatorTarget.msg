# The scripted operator's desired trajectory x_d of the bundled simulation (paper Sec. 5), per tick.
std_msgs/Header header
float64 position           # x_d [m]
float64 velocity           # dx_d/dt [m/s]
string phase               # trajectory phase label: free or contact (the Fig. 15 phases)
uint32 segment             # index of the trajectory segment (0: 0.36 Hz, 1: 0.72 Hz, 2: pushes)
float64 trajectory_time    # trajectory time t of x_d(t) [s] (whole periods since the start); < 0 before the start
