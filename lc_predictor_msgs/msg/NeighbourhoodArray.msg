# Neighbourhoods of all selected targets at one time step (stamp copied from the tracker input).

std_msgs/Header header
Neighbourhood[] neighbourhoods
