# Ground truth for one vehicle at one time step, for regression tests on recorded data.

uint8 LANE_CHANGE_LEFT=0
uint8 LANE_CHANGE_RIGHT=1
uint8 LANE_KEEP=2
uint8 UNDEFINED=255               # neither a change within the horizon nor a full horizon kept

uint32 vehicle_id
uint8 label                       # one of the constants above
float64 time_to_lane_change       # seconds until the lane change; -1 when none follows
