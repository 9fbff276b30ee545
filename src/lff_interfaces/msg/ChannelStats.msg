# What the delay-injecting channel actually did, per relayed topic, published periodically.
std_msgs/Header header
string[] topics            # input topic names
string[] directions        # "forward" (master to slave) or "backward"
float64[] configured_delay # configured mean delay [s]
float64[] measured_delay_mean   # mean applied delay since last report [s]
float64[] measured_delay_p99    # 99th percentile applied delay since last report [s]
float64[] measured_delay_last   # last applied delay [s]
uint64[] received          # messages received since start
uint64[] forwarded         # messages forwarded since start
uint64[] dropped           # messages dropped on purpose (loss model) since start
