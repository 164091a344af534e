# One object from a perception tracker, in a Cartesian map frame (header.frame_id of the array,
# the frame of the lane map). Positions refer to the centre of the object's bounding box.
# x, y, yaw and the velocity are required; the acceleration and covariances are optional.
# Units are SI; angles are counter-clockwise from the frame's x axis.

uint32 id                          # stable track id, unique among the objects of one message
bool is_host                       # true for the host (ego) vehicle itself
float64 x                          # centre, map frame (m)
float64 y                          # centre, map frame (m)
float64 yaw                        # heading of the object's front, map frame (rad)
float64 vx                         # velocity over ground along the map x axis (m/s)
float64 vy                         # velocity over ground along the map y axis (m/s)
bool has_acceleration              # whether ax, ay are measured
float64 ax                         # acceleration along the map x axis (m/s^2)
float64 ay                         # acceleration along the map y axis (m/s^2)
float32 length                     # bounding-box length along yaw (m)
float32 width                      # bounding-box width (m)
bool has_covariance                # whether the two covariances below are given
float64[9] pose_covariance         # of (x, y, yaw), row-major 3x3 (m^2, m rad, rad^2)
float64[4] velocity_covariance     # of (vx, vy), row-major 2x2 (m^2/s^2)
