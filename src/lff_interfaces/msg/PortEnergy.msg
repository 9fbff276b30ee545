# One side of the channel TDPA (Time Delay Power Network): the cumulative energies observed at this
# side's port, sent to the other side every control tick. Arrays have one entry per DoF.
std_msgs/Header header
uint64 seq                 # sender tick counter, strictly increasing (receivers drop older samples)
float64[] energy_in        # cumulative energy that entered the channel at this port [J]
float64[] energy_out       # cumulative energy that left the channel at this port [J]
float64[] position         # port position [m or rad]: x_m on the master side, x_s on the slave side
