# Predictions for all targets of one input frame.
# header: copied from the input the predictions are for: stamp = the tracker message's stamp
# (through the neighbourhoods, which carry it unchanged; on the map-frame input, the 0.1 s grid
# time the tracks were resampled to), frame_id = the input's road frame. It is the only stamp:
# every prediction below is for this instant.

std_msgs/Header header
LaneChangePrediction[] predictions
