# Predicted manoeuvre of one vehicle over the next seconds. Probabilities are finite and sum to 1.

uint8 LANE_CHANGE_LEFT=0
uint8 LANE_CHANGE_RIGHT=1
uint8 LANE_KEEP=2

uint32 vehicle_id
float32 probability_lane_change_left
float32 probability_lane_change_right
float32 probability_lane_keep
uint8 maneuver                    # argmax of the probabilities: one of the constants above
uint16 history_length             # steps of history the prediction used (the model wants 30)
bool characteristics_valid        # false: predicted without valid IDM/MOBIL characteristics
