# Characteristics of all tracked vehicles at one time step (stamp of the input neighbourhoods).

std_msgs/Header header
DrivingCharacteristics[] characteristics
