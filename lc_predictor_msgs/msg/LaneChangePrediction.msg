# Predicted manoeuvre of one vehicle within the next `horizon`. Probabilities are finite and sum
# to 1. There is no per-prediction stamp: all predictions of one LaneChangePredictionArray are for
# the same input frame, whose stamp is the array's header.stamp.
# Lanes are counted from the left as in the input (TrackedObject.lane_index): 1 = leftmost.

# manoeuvres (the order of the probabilities; lc_predictor/maneuvers.py holds the same values)
uint8 LANE_CHANGE_LEFT=0          # LCL: into the lane to the left (lane index - 1)
uint8 LANE_CHANGE_RIGHT=1         # LCR: into the lane to the right (lane index + 1)
uint8 LANE_KEEP=2                 # LK: stays in its lane

uint8 LANE_NONE=0                 # target_lane when the manoeuvre points at a lane that is not there

uint32 vehicle_id                       # track id, as TrackedObject.id of the input
float32 probability_lane_change_left    # P(LCL within horizon), 0..1
float32 probability_lane_change_right   # P(LCR within horizon), 0..1
float32 probability_lane_keep           # P(LK for the whole horizon), 0..1
uint8 maneuver                    # argmax of the probabilities: one of the manoeuvre constants
builtin_interfaces/Duration horizon     # how far ahead the probabilities look: the model's label horizon (s)
uint8 current_lane                # lane the vehicle is in at the stamp (lane index, 1 = leftmost)
uint8 target_lane                 # lane of `maneuver`: current_lane - 1 (LCL), + 1 (LCR) or current_lane (LK); LANE_NONE if that lane does not exist
bool has_time_to_lane_change      # false: the model has no time-to-lane-change head, the two fields below are 0
float32 time_to_lane_change       # expected time until the vehicle's lane index changes (its centre crosses the marking), given it changes lane within horizon (s, 0..horizon)
float32 time_to_lane_change_std   # spread of that time: one standard deviation (s)
uint16 history_length             # steps of history the prediction used (0.1 s each; the model wants 30)
bool characteristics_valid        # false: predicted without valid IDM/MOBIL characteristics
