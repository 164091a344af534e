# All objects a tracker reports for one time step in a map frame; header.stamp is the
# measurement time, header.frame_id the frame of x, y (must be the lane map's frame).
# Any rate of 5-30 Hz; the adapter resamples to the 0.1 s grid by the stamps.

std_msgs/Header header
MapObject[] objects
