# Neighbourhoods of all selected targets at one time step (stamp copied from the tracker input),
# as column arrays. Each target has seven slots, the paper's sensing vector: the target itself,
# the preceding and following vehicle in the target's own (old) lane, in the lane to its left and
# in the lane to its right (SLOT_* below). Slot arrays hold SLOT_COUNT entries per target,
# target-major: slot k of target i is at index SLOT_COUNT * i + k. Per-target arrays hold one
# entry per target. Every value of an absent slot (present false) is zero.

uint8 SLOT_TARGET=0
uint8 SLOT_OLD_PRECEDING=1
uint8 SLOT_OLD_FOLLOWING=2
uint8 SLOT_LEFT_PRECEDING=3
uint8 SLOT_LEFT_FOLLOWING=4
uint8 SLOT_RIGHT_PRECEDING=5
uint8 SLOT_RIGHT_FOLLOWING=6
uint8 SLOT_COUNT=7

std_msgs/Header header

# per slot (SLOT_COUNT entries per target)
bool[] present                    # false when no such vehicle (or no such lane) exists
uint32[] id                       # track id
float64[] position                # longitudinal position of the front bumper (m)
float64[] velocity                # longitudinal speed (m/s)
float64[] acceleration            # longitudinal acceleration, measured or derived (m/s^2)
uint8[] lane                      # lane index, 1 = leftmost
float32[] length                  # vehicle length (m), for bumper-to-bumper gaps
float64[] lateral_offset          # lateral offset from the centre of its lane, positive right (m)
float64[] lateral_velocity        # lateral speed, positive to the right (m/s)

# per target
bool[] left_lane_exists           # false on the leftmost lane
bool[] right_lane_exists          # false on the rightmost lane
