# A target vehicle and the six neighbours of the method: preceding and following vehicle in the
# target's own (old) lane, in the lane to its left and in the lane to its right.

VehicleState target
VehicleState old_preceding
VehicleState old_following
VehicleState left_preceding
VehicleState left_following
VehicleState right_preceding
VehicleState right_following
bool left_lane_exists             # false on the leftmost lane
bool right_lane_exists            # false on the rightmost lane
