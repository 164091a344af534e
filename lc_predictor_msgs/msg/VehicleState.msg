# State of one vehicle of a neighbourhood: the paper's w = [position, velocity, lane] plus what
# the estimator and the lateral features need. All fields are zero when present is false.

bool present                      # false when no such vehicle (or no such lane) exists
uint32 id                         # track id
float64 position                  # longitudinal position of the front bumper (m)
float64 velocity                  # longitudinal speed (m/s)
float64 acceleration              # longitudinal acceleration, measured or derived (m/s^2)
uint8 lane                        # lane index, 1 = leftmost
float32 length                    # vehicle length (m), for bumper-to-bumper gaps
float64 lateral_offset            # lateral offset from the centre of its lane, positive right (m)
float64 lateral_velocity          # lateral speed, positive to the right (m/s)
