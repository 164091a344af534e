# Predictions for all targets at one time step (stamp of the input neighbourhoods).

std_msgs/Header header
LaneChangePrediction[] predictions
