# Ground-truth labels of all vehicles at one time step; horizon_s is the label horizon used.

std_msgs/Header header
float64 horizon_s
LaneChangeLabel[] labels
