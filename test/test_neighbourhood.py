"""Tests of the neighbourhood search on hand-built frames."""

from lc_predictor.traffic.neighbourhood import (build_neighbourhoods, gap_to_preceding,
                                                LEFT_FOLLOWING, LEFT_PRECEDING, OLD_FOLLOWING,
                                                OLD_PRECEDING, RIGHT_FOLLOWING, RIGHT_PRECEDING,
                                                SLOTS, TARGET)
from lc_predictor.traffic.trajectories import FRAME_PERIOD_S, LANE_WIDTH_M, Trajectories
import numpy as np
import pytest


def make(rows):
    """Build a table from (id, frame, lane, s) tuples; d at the lane centre + 0.1 m."""
    vid, frame, lane, s = (np.array(c) for c in zip(*rows))
    n = len(vid)
    return Trajectories(
        vehicle_id=vid, frame=frame, time_s=frame * FRAME_PERIOD_S, s=s,
        d=(lane - 0.5) * LANE_WIDTH_M + 0.1, v=10.0 + vid, a=0.1 * vid,
        length=np.full(n, 4.0), width=np.full(n, 1.8), lane=lane, vd=0.01 * vid)


def row_of(nbh, vehicle, frame=0):
    """Return the index of the one row of a target at a frame."""
    hits = np.flatnonzero((nbh.target_id == vehicle) & (nbh.frame == frame))
    assert hits.shape == (1,)
    return hits[0]


def test_full_neighbourhood_in_the_middle_lane():
    """Find all six neighbours with their states, offsets and gap."""
    traj = make([(1, 0, 2, 50.0), (2, 0, 2, 70.0), (3, 0, 2, 30.0), (4, 0, 2, 90.0),
                 (5, 0, 1, 60.0), (6, 0, 1, 40.0), (7, 0, 3, 55.0), (8, 0, 3, 50.0),
                 (9, 0, 3, 20.0)])
    nbh = build_neighbourhoods(traj, lane_count=3)
    r = row_of(nbh, 1)
    assert list(nbh.ids[r]) == [1, 2, 3, 5, 6, 7, 8]
    assert nbh.present[r].all()
    assert nbh.left_lane_exists[r] and nbh.right_lane_exists[r]
    assert nbh.s[r, OLD_PRECEDING] == 70.0
    assert nbh.v[r, LEFT_PRECEDING] == 15.0
    assert nbh.a[r, RIGHT_FOLLOWING] == pytest.approx(0.8)
    assert nbh.vd[r, RIGHT_PRECEDING] == pytest.approx(0.07)
    assert nbh.lane[r, LEFT_FOLLOWING] == 1
    assert nbh.length[r, TARGET] == 4.0
    np.testing.assert_allclose(nbh.lateral_offset[r], 0.1)
    # Gap: 70 - 4 - 50.
    assert gap_to_preceding(nbh, OLD_PRECEDING)[r] == pytest.approx(16.0)
    # The right follower at the same s as the target counts as following (s <= target's s).
    assert nbh.ids[r, RIGHT_FOLLOWING] == 8


def test_lane_edges_and_ramp():
    """Give lane 1 no left, the last mainline lane no right, the ramp lane 6 on its left."""
    traj = make([(1, 0, 1, 50.0), (2, 0, 2, 60.0), (3, 0, 6, 50.0), (4, 0, 7, 40.0),
                 (5, 0, 6, 45.0)])
    nbh = build_neighbourhoods(traj, lane_count=6)
    r1, r3, r4 = row_of(nbh, 1), row_of(nbh, 3), row_of(nbh, 4)
    assert not nbh.left_lane_exists[r1] and nbh.right_lane_exists[r1]
    assert not nbh.present[r1, LEFT_PRECEDING] and not nbh.present[r1, LEFT_FOLLOWING]
    assert nbh.ids[r1, RIGHT_PRECEDING] == 2
    # Lane 6 is the rightmost mainline lane: the ramp lane 7 is not its right lane.
    assert nbh.left_lane_exists[r3] and not nbh.right_lane_exists[r3]
    assert nbh.ids[r3, RIGHT_FOLLOWING] == -1 and nbh.ids[r3, OLD_FOLLOWING] == 5
    # The ramp lane 7 has lane 6 to its left, nothing to its right.
    assert nbh.left_lane_exists[r4] and not nbh.right_lane_exists[r4]
    assert nbh.ids[r4, LEFT_PRECEDING] == 5
    assert nbh.ids[r4, LEFT_FOLLOWING] == -1
    absent = ~nbh.present
    assert (nbh.ids[absent] == -1).all() and (nbh.s[absent] == 0).all()
    assert (nbh.lane[absent] == 0).all() and (nbh.lateral_offset[absent] == 0).all()


def test_single_vehicle_has_no_neighbours():
    """Leave every neighbour slot absent for a lone vehicle."""
    nbh = build_neighbourhoods(make([(7, 3, 2, 10.0)]), lane_count=3)
    assert len(nbh) == 1
    assert nbh.present[0, TARGET] and not nbh.present[0, 1:].any()
    assert list(nbh.ids[0]) == [7] + [-1] * (len(SLOTS) - 1)
    assert nbh.frame[0] == 3 and nbh.time_s[0] == pytest.approx(0.3)


def test_ties_in_s_pick_the_smallest_id_and_never_the_target():
    """Break ties in s by id and never return the target itself."""
    traj = make([(5, 0, 2, 50.0), (3, 0, 2, 50.0), (4, 0, 2, 50.0), (9, 0, 2, 60.0),
                 (8, 0, 2, 60.0), (1, 0, 1, 50.0), (2, 0, 1, 50.0)])
    nbh = build_neighbourhoods(traj, lane_count=2)
    for target, follower in ((3, 4), (4, 3), (5, 3)):
        r = row_of(nbh, target)
        assert nbh.ids[r, OLD_FOLLOWING] == follower
        assert nbh.ids[r, OLD_PRECEDING] == 8
        assert nbh.ids[r, LEFT_FOLLOWING] == 1
        assert nbh.ids[r, LEFT_PRECEDING] == -1
    r8 = row_of(nbh, 8)
    assert nbh.ids[r8, OLD_FOLLOWING] == 9 and nbh.ids[r8, OLD_PRECEDING] == -1
    r9 = row_of(nbh, 9)
    assert nbh.ids[r9, OLD_FOLLOWING] == 8


def test_several_frames_are_independent_and_sorted():
    """Search each frame on its own and sort rows by (frame, target_id)."""
    traj = make([(2, 1, 1, 20.0), (1, 1, 1, 10.0), (1, 0, 1, 30.0), (2, 0, 1, 20.0),
                 (3, 1, 2, 15.0)])
    nbh = build_neighbourhoods(traj, lane_count=2)
    assert list(nbh.frame) == [0, 0, 1, 1, 1]
    assert list(nbh.target_id) == [1, 2, 1, 2, 3]
    # Frame 0: 1 ahead of 2; frame 1: 2 ahead of 1. Vehicle 3 exists only in frame 1.
    assert nbh.ids[0, OLD_FOLLOWING] == 2 and nbh.ids[0, OLD_PRECEDING] == -1
    assert nbh.ids[2, OLD_PRECEDING] == 2 and nbh.ids[2, RIGHT_PRECEDING] == 3
    assert nbh.ids[1, RIGHT_PRECEDING] == -1 and nbh.ids[1, RIGHT_FOLLOWING] == -1
    assert nbh.ids[4, LEFT_PRECEDING] == 2 and nbh.ids[4, LEFT_FOLLOWING] == 1


def test_target_ids_selects_targets_but_not_neighbours():
    """Restrict the targets while still finding neighbours among all vehicles."""
    traj = make([(1, 0, 1, 10.0), (2, 0, 1, 20.0), (1, 1, 1, 11.0), (2, 1, 1, 21.0)])
    nbh = build_neighbourhoods(traj, lane_count=1, target_ids=np.array([1]))
    assert list(nbh.target_id) == [1, 1]
    assert list(nbh.ids[:, OLD_PRECEDING]) == [2, 2]
    sub = nbh.select(nbh.frame == 1)
    assert len(sub) == 1 and sub.s[0, TARGET] == 11.0


def test_matches_brute_force_on_random_traffic():
    """Agree with a brute-force search on random crowded frames with ties."""
    rng = np.random.default_rng(3)
    n = 300
    rows = [(i % 60 + 1, i // 60, int(rng.integers(1, 5)), float(rng.integers(0, 40)))
            for i in range(n)]
    traj = make(rows)
    nbh = build_neighbourhoods(traj, lane_count=3)
    for r in range(len(nbh)):
        me = nbh.ids[r, TARGET]
        f = nbh.frame[r]
        same = (traj.frame == f) & (traj.vehicle_id != me)
        s0 = nbh.s[r, TARGET]
        lane0 = nbh.lane[r, TARGET]
        left = 3 if lane0 > 3 else lane0 - 1
        right = lane0 + 1 if lane0 < 3 else 0
        for lane, sp, sf in ((lane0, OLD_PRECEDING, OLD_FOLLOWING),
                             (left, LEFT_PRECEDING, LEFT_FOLLOWING),
                             (right, RIGHT_PRECEDING, RIGHT_FOLLOWING)):
            cand = same & (traj.lane == lane) & (lane > 0)
            ahead = np.flatnonzero(cand & (traj.s > s0))
            behind = np.flatnonzero(cand & (traj.s <= s0))
            want_p = -1 if not ahead.size else min(
                ahead, key=lambda i: (traj.s[i], traj.vehicle_id[i]))
            want_f = -1 if not behind.size else min(
                behind, key=lambda i: (-traj.s[i], traj.vehicle_id[i]))
            assert nbh.ids[r, sp] == (-1 if want_p < 0 else traj.vehicle_id[want_p])
            assert nbh.ids[r, sf] == (-1 if want_f < 0 else traj.vehicle_id[want_f])


def test_empty_table():
    """Return an empty result for an empty table."""
    empty = make([(1, 0, 1, 0.0)]).select(np.zeros(1, dtype=bool))
    nbh = build_neighbourhoods(empty, lane_count=3)
    assert len(nbh) == 0 and nbh.ids.shape == (0, 7)
