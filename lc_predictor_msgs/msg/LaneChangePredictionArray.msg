# Predictions for all targets of one input frame.
# header: of the input frame the predictions are for. stamp: the tracker message's stamp, or,
# when the node resamples its input to the model's 0.1 s grid (parameter resample_input, on by
# default), the grid time the tracks were brought to (equal to the message stamp for input on
# the grid); frame_id: the input's. It is the only stamp: every prediction below is for this
# instant (predictions carry no stamp of their own).

std_msgs/Header header
LaneChangePrediction[] predictions
