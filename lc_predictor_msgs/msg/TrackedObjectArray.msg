# All objects a tracker reports for one time step; header.stamp is the measurement time.

std_msgs/Header header
TrackedObject[] objects
