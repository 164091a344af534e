# Longitudinal (IDM) and lateral (MOBIL) driving characteristics of one vehicle, estimated over
# the last window of its history. Values are finite; check the validity flags before use.

uint32 vehicle_id
float64 time_headway              # IDM T (s)
float64 max_acceleration          # IDM a (m/s^2)
float64 acceleration_exponent     # IDM delta (1)
float64 fitting_error             # mean absolute error of IDM vs measured acceleration (m/s^2)
uint16 window_length              # steps of history the estimate is based on
bool idm_valid                    # false: no estimate yet or window unusable (values are defaults)
float64 incentive_left            # MOBIL incentive I_lcl (m/s^2); 0 when no left lane
float64 incentive_right           # MOBIL incentive I_lcr (m/s^2); 0 when no right lane
bool left_lane_exists
bool right_lane_exists
bool safe_left                    # MOBIL safety criterion for the new left follower
bool safe_right                   # MOBIL safety criterion for the new right follower
int32 cluster_index               # eTS centre that set this step's bounds, -1 if none
uint16 cluster_count              # number of eTS centres of this vehicle
