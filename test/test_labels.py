"""Tests of lane-change events, row labels and event statistics."""

from lc_predictor import maneuvers
from lc_predictor.traffic.labels import (exposure, label_rows, lane_change_events, LEFT, MERGE,
                                         read_lane_change_events_csv, RIGHT, summarise_events)
from lc_predictor.traffic.ngsim import FEET_TO_M
from lc_predictor.traffic.trajectories import Trajectories
import numpy as np
import pytest


def track(vehicle, lanes, first_frame=0, speed=10.0):
    """Return one vehicle's rows at 10 Hz with the given lane sequence."""
    n = len(lanes)
    frame = first_frame + np.arange(n)
    return Trajectories(
        vehicle_id=np.full(n, vehicle), frame=frame, time_s=frame * 0.1,
        s=speed * 0.1 * np.arange(n), d=np.zeros(n), v=np.full(n, speed), a=np.zeros(n),
        length=np.full(n, 4.0), width=np.full(n, 1.8), lane=np.array(lanes))


def test_left_right_and_merge_events():
    """Find a left, a right change and an on-ramp merge."""
    traj = Trajectories.concatenate([
        track(1, [3] * 20 + [2] * 20 + [3] * 15),
        track(2, [7] * 12 + [6] * 30),
    ])
    ev = lane_change_events(traj, lane_count=6)
    assert list(ev.vehicle_id) == [1, 1, 2]
    assert list(ev.frame) == [20, 40, 12]
    np.testing.assert_allclose(ev.time_s, [2.0, 4.0, 1.2])
    assert list(ev.kind) == [LEFT, RIGHT, MERGE]
    assert list(ev.from_lane) == [3, 2, 7] and list(ev.to_lane) == [2, 3, 6]
    assert ev.s[0] == pytest.approx(20.0)


def test_flicker_shorter_than_dwell_is_ignored():
    """Drop lanes held shorter than the dwell; exactly the dwell counts."""
    # 3 -> 2 with a 0.5 s flicker back to 3; then a 0.9 s excursion to 1 that comes back.
    lanes = [3] * 20 + [2] * 3 + [3] * 5 + [2] * 30 + [1] * 9 + [2] * 20
    ev = lane_change_events(track(1, lanes), lane_count=6, min_dwell_s=1.0)
    assert list(ev.frame) == [28] and list(ev.kind) == [LEFT]
    # Exactly the dwell (10 frames = 1.0 s) counts.
    ev = lane_change_events(track(1, [3] * 10 + [2] * 10), lane_count=6, min_dwell_s=1.0)
    assert list(ev.frame) == [10]


def test_no_event_across_a_frame_gap_or_from_unknown_lane():
    """Make no event across a gap and skip unknown-lane runs."""
    traj = Trajectories.concatenate([
        track(1, [2] * 15), track(1, [3] * 15, first_frame=30)])
    assert len(lane_change_events(traj, lane_count=6)) == 0
    ev = lane_change_events(track(4, [2] * 15 + [0] * 15 + [3] * 15), lane_count=6)
    assert list(ev.frame) == [30] and list(ev.from_lane) == [2]


def test_labels_before_left_change_and_keep():
    """Label the horizon before a left change LCL, full horizons LK, the end UNDEFINED."""
    traj = track(1, [3] * 50 + [2] * 40)
    ev = lane_change_events(traj, lane_count=6)
    lab = label_rows(traj, ev, horizon_s=3.0)
    label, ttc = lab.label, lab.time_to_change_s
    # Change at frame 50: frames 20..49 are LCL, time to change (50 - f) / 10.
    assert (label[20:50] == maneuvers.LANE_CHANGE_LEFT).all()
    np.testing.assert_allclose(ttc[20:50], (50 - np.arange(20, 50)) * 0.1)
    # Frames 0..19 see no change within 3 s and are observed 3 s on: LK.
    assert (label[:20] == maneuvers.LANE_KEEP).all() and (ttc[:20] == -1.0).all()
    # After the change, rows with 3 s of track left are LK, the last 3 s UNDEFINED.
    assert (label[50:60] == maneuvers.LANE_KEEP).all()
    assert (label[60:] == maneuvers.UNDEFINED).all() and (ttc[60:] == -1.0).all()


def test_labels_right_merge_and_row_order():
    """Label LCR before a right change, UNDEFINED before a merge, in the input row order."""
    traj = Trajectories.concatenate([track(2, [7] * 40 + [6] * 40),
                                     track(5, [4] * 40 + [5] * 40)])
    shuffled = traj.select(np.random.default_rng(0).permutation(len(traj)))
    lab = label_rows(shuffled, lane_change_events(shuffled, lane_count=6), horizon_s=2.0)
    vehicle, frame = shuffled.vehicle_id, shuffled.frame
    before = (frame >= 20) & (frame < 40)
    assert (lab.label[(vehicle == 5) & before] == maneuvers.LANE_CHANGE_RIGHT).all()
    assert (lab.label[(vehicle == 2) & before] == maneuvers.UNDEFINED).all()
    assert (lab.time_to_change_s[(vehicle == 2) & before] == -1.0).all()
    assert (lab.label[(vehicle == 2) & (frame < 20)] == maneuvers.LANE_KEEP).all()
    row = np.flatnonzero((vehicle == 5) & (frame == 39))[0]
    assert lab.time_to_change_s[row] == pytest.approx(0.1)


def test_labels_without_events():
    """Label LK only where a full horizon is observed."""
    traj = track(1, [2] * 35)
    lab = label_rows(traj, lane_change_events(traj, lane_count=6), horizon_s=3.0)
    assert (lab.label[:5] == maneuvers.LANE_KEEP).all()
    assert (lab.label[5:] == maneuvers.UNDEFINED).all()


def test_summary_and_exposure():
    """Count the kinds and divide by the driven distance and time."""
    traj = Trajectories.concatenate([
        track(1, [3] * 20 + [2] * 20 + [3] * 20), track(2, [7] * 12 + [6] * 49)])
    ev = lane_change_events(traj, lane_count=6)
    km, hours = exposure(traj)
    # Each vehicle drives 59 frames * 1 m and 5.9 s (vehicle 2: 60 frames, 6.0 s).
    assert km == pytest.approx((59 + 60) / 1000.0)
    assert hours == pytest.approx((5.9 + 6.0) / 3600.0)
    summary = summarise_events(ev, vehicle_km=km, vehicle_hours=hours)
    assert (summary.left, summary.right, summary.merge) == (1, 1, 1)
    assert summary.per_vehicle_km == pytest.approx(2 / km)
    assert summary.per_vehicle_hour == pytest.approx(2 / hours)
    assert summary.left_share == 0.5


def test_read_lane_change_events_csv(tmp_path):
    """Read the I-80 event list, feet to metres, merges told apart."""
    path = tmp_path / 'ev.csv'
    path.write_text('ID,Frame,Local_Y,Previous_Lane,New_Lane,Following,Following_Y\n'
                    '7,181,134.69,5,6,41,80.0\n5,492,664.009,7,6,7,589.436\n'
                    '12,488,72.205,2,1,39,72.062\n')
    ev = read_lane_change_events_csv(path)
    assert list(ev.vehicle_id) == [5, 7, 12]
    assert list(ev.kind) == [MERGE, RIGHT, LEFT]
    np.testing.assert_allclose(ev.s, np.array([664.009, 134.69, 72.205]) * FEET_TO_M)
    np.testing.assert_allclose(ev.time_s, [49.2, 18.1, 48.8])


def test_real_i80_event_statistics(shared_path):
    """Reproduce the counts of the real I-80 event list."""
    ev = read_lane_change_events_csv(shared_path('ngsim', 'i80_lane_change_events.csv'))
    summary = summarise_events(ev)
    # README: 823 events, 659 to a lower lane id (175 of them 7 -> 6 merges), 164 to a higher.
    assert len(ev) == 823
    assert (summary.left, summary.right, summary.merge) == (659 - 175, 164, 175)
