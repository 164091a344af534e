# Longitudinal (IDM) and lateral (MOBIL) driving characteristics of one vehicle. T and a are the
# driver's estimate over the windows of its history that could tell them (validity OK): a joint
# fit of their pooled steps, or a combination of their fits; values are finite; check the
# validity flags before use.

# validity: reason code of this frame's 3 s window (lc_predictor.estimation.identifiability)
uint8 VALIDITY_OK = 0                # the window tells T: it feeds the driver's estimate
uint8 VALIDITY_NO_DATA = 1           # no window fitted (no usable steps yet)
uint8 VALIDITY_TOO_SHORT = 2         # too few samples of the vehicle in the window
uint8 VALIDITY_NO_LEADER = 3         # too few steps with a leader ahead in the lane
uint8 VALIDITY_STANDSTILL = 4        # too few moving steps
uint8 VALIDITY_FREE_ROAD = 5         # leader too far (time gap): IDM's interaction term is small
uint8 VALIDITY_POOR_FIT = 6          # IDM does not explain the window (lane change, other leader)
uint8 VALIDITY_NOT_IDENTIFIABLE = 7  # T barely changes the fit, or trades off against v0/s0/b

uint32 vehicle_id
float64 time_headway              # IDM T of the driver (s)
float64 time_headway_std          # its standard deviation (s); prior spread if none yet
float64 max_acceleration          # IDM a of the driver (m/s^2)
float64 max_acceleration_std      # its standard deviation (m/s^2); prior spread if not told
float64 acceleration_exponent     # IDM delta of the last window fit (1)
float64 fitting_error             # mean absolute error of IDM vs measured acceleration (m/s^2)
uint16 window_length              # usable steps of history in this frame's window
bool idm_valid                    # true: T usable, its std <= max_time_headway_sd_s (0.12 s;
                                  # a: see its std); false: not yet (too few OK windows, a
                                  # restart) or no longer (no OK window for minutes, Kalman
                                  # memory); defaults/last fit where it has none at all
uint8 validity                    # reason code of this frame's window (VALIDITY_*)
float64 incentive_left            # MOBIL incentive I_lcl (m/s^2); 0 when no left lane
float64 incentive_right           # MOBIL incentive I_lcr (m/s^2); 0 when no right lane
bool left_lane_exists
bool right_lane_exists
bool safe_left                    # MOBIL safety criterion for the new left follower
bool safe_right                   # MOBIL safety criterion for the new right follower
int32 cluster_index               # eTS centre that set this step's bounds, -1 if none
uint16 cluster_count              # number of eTS centres of this vehicle
