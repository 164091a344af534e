"""Traffic data: trajectories, NGSIM/SUMO/CommonRoad input, neighbourhoods and labels (numpy)."""
