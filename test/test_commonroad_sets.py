"""Test of the merged US-101 dev set (dev + dev_extra archives, one entry per recording)."""

from lc_predictor.traffic.commonroad_import import load_dev_set
from lc_predictor.traffic.commonroad_sets import DEV_ARCHIVES, load_dev_union
import numpy as np


def test_dev_union_adds_the_extra_vehicles_once_per_recording(shared_path):
    for parts in DEV_ARCHIVES:
        shared_path(*parts)
    union = load_dev_union(input_mode='tracker')
    dev = {rec.name: rec for rec in load_dev_set(smooth=False)}
    assert [rec.name for rec in union] == list(dev)  # the extra files add no recording
    added = 0
    for rec in union:
        traj = rec.trajectories
        key = traj.vehicle_id.astype(np.int64) * 100_000 + traj.frame
        assert len(np.unique(key)) == len(key)  # every vehicle once per frame
        ids, old_ids = set(np.unique(traj.vehicle_id)), set(np.unique(
            dev[rec.name].trajectories.vehicle_id))
        assert old_ids <= ids
        added += len(ids - old_ids)
    # README: 143 vehicles of dev_extra are in no other US-101 file (this import finds 144)
    assert 130 <= added <= 150
