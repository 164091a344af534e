# One object from a perception tracker, in a road-aligned (Frenet) frame.
# s runs along the road in the driving direction; d is measured from the left road edge,
# positive to the right. Units are SI.

uint8 LANE_UNKNOWN=0             # lane_index value when the tracker does not know the lane

uint32 id                         # stable track id, unique among the objects of one message
bool is_host                      # true for the host (ego) vehicle itself
float64 s                         # longitudinal position of the front bumper (m)
float64 d                         # lateral position of the centre from the left road edge (m)
float64 longitudinal_velocity     # speed along the road (m/s)
bool has_lateral_velocity         # whether lateral_velocity is measured
float64 lateral_velocity          # rate of d, positive to the right (m/s)
bool has_acceleration             # whether longitudinal_acceleration is measured
float64 longitudinal_acceleration # acceleration along the road (m/s^2)
float32 length                    # vehicle length (m)
float32 width                     # vehicle width (m)
uint8 lane_index                  # 1 = leftmost lane; LANE_UNKNOWN: derived from d by the adapter
