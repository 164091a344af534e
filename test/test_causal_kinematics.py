"""Tests of the causal per-track rate filters and the tracker / as-recorded input modes."""

from lc_predictor.traffic.causal_kinematics import (apply_input_mode, causal_kinematics,
                                                    CausalKinematics, LATERAL_SETTINGS,
                                                    RateFilterSettings, TrackRateFilter)
from lc_predictor.traffic.smoothing import smooth_kinematics
from lc_predictor.traffic.trajectories import Trajectories
import numpy as np
import pytest


def reference_filter(times, z, cfg):
    """Filter one track with a plain 2x2 Kalman filter (the textbook matrices)."""
    x, p, last, out = None, None, None, []
    r = cfg.measurement_sd ** 2
    for t, zk in zip(times, z):
        if x is None or t - last > cfg.max_gap_s:
            x = np.array([zk, 0.0])
            p = np.diag([r, cfg.initial_rate_sd ** 2])
        else:
            dt = t - last
            f = np.array([[1.0, dt], [0.0, 1.0]])
            g = np.array([[dt ** 2 / 2.0], [dt]])
            x = f @ x
            p = f @ p @ f.T + cfg.rate_change_sd ** 2 * (g @ g.T)
            k = p[:, 0] / (p[0, 0] + r)
            x = x + k * (zk - x[0])
            p = p - np.outer(k, p[0])
        last = t
        out.append(x[1])
    return np.array(out)


def table(vehicle, frame, d, v):
    """Build a table from per-row arrays."""
    n = len(d)
    return Trajectories(vehicle_id=vehicle, frame=frame, time_s=np.asarray(frame) * 0.1,
                        s=np.arange(n) * 1.0, d=d, v=v, a=np.full(n, 0.3),
                        length=np.full(n, 4.5), width=np.full(n, 1.8),
                        lane=np.ones(n, dtype=int))


def random_traffic(seed=0):
    """Three vehicles, one with a gap of five frames, rows shuffled."""
    rng = np.random.default_rng(seed)
    parts = []
    for vid, frames in ((3, np.arange(0, 40)), (1, np.arange(5, 30)),
                        (7, np.concatenate((np.arange(10, 20), np.arange(25, 45))))):
        d = 5.0 + 0.4 * np.sin(frames / 7.0) + rng.normal(0, 0.05, frames.size)
        parts.append(table(np.full(frames.size, vid), frames, d, 20.0 + rng.normal(0, 0.2,
                                                                                   frames.size)))
    traj = Trajectories.concatenate(parts)
    return traj.select(rng.permutation(len(traj)))


def test_table_path_equals_one_textbook_filter_per_vehicle():
    """The batched bookkeeping (insert, sort, gaps) gives each vehicle its own Kalman filter."""
    traj = random_traffic()
    out = causal_kinematics(traj)
    for vid in np.unique(traj.vehicle_id):
        rows = np.flatnonzero(traj.vehicle_id == vid)
        rows = rows[np.argsort(traj.frame[rows])]
        expected = reference_filter(traj.time_s[rows], traj.d[rows], LATERAL_SETTINGS)
        np.testing.assert_allclose(out.vd[rows], expected, atol=1e-12)
    # the gap of vehicle 7 (0.5 s > max_gap_s) restarts its track: rate 0 again
    restart = np.flatnonzero((traj.vehicle_id == 7) & (traj.frame == 25))
    assert out.vd[restart] == 0.0


def test_tracker_mode_is_causal():
    """Changing the samples after frame k leaves every output up to frame k unchanged."""
    traj = random_traffic(1)
    later = traj.frame > 20
    changed = Trajectories(**{n: getattr(traj, n).copy() for n in Trajectories.column_names()})
    changed.d[later] += 3.0
    changed.v_raw[later] += 5.0
    a, b = causal_kinematics(traj), causal_kinematics(changed)
    early = ~later
    np.testing.assert_array_equal(a.vd[early], b.vd[early])
    assert np.abs(a.vd[later] - b.vd[later]).max() > 0.1
    # centred smoothing looks ahead: the same change moves earlier rows
    sa, sb = smooth_kinematics(traj), smooth_kinematics(changed)
    assert np.abs(sa.vd[early] - sb.vd[early]).max() > 0.1


def test_filter_tracks_a_noisy_ramp():
    """A car drifting at 0.5 m/s under 5 cm position noise reads about 0.5 m/s after 2 s."""
    rng = np.random.default_rng(2)
    bank = CausalKinematics()
    out = []
    for k in range(60):
        t = 0.1 * k
        vd, a = bank.update(np.array([4]), t, np.array([0.5 * t + rng.normal(0, 0.05)]),
                            np.array([20.0 + t]))
        out.append((vd[0], a[0]))
    out = np.array(out)
    assert abs(out[20:, 0].mean() - 0.5) < 0.05
    assert np.abs(out[20:, 1] - 1.0).max() < 0.1


def test_state_dropped_with_the_track_and_on_time_going_back():
    """Silent tracks are forgotten; a stamp going back restarts; a repeated stamp is a no-op."""
    cfg = RateFilterSettings(measurement_sd=0.1, rate_change_sd=1.0, initial_rate_sd=0.5,
                             forget_after_s=1.0)
    bank = TrackRateFilter(cfg)
    for k in range(5):
        bank.update(np.array([1, 2]), 0.1 * k, np.array([0.1 * k, 1.0]))
    assert len(bank) == 2
    value, rate = bank.update(np.array([1]), 0.4, np.array([9.0]))  # same stamp again
    assert rate[0] > 0 and value[0] < 1.0
    for k in range(5, 17):
        bank.update(np.array([1]), 0.1 * k, np.array([0.1 * k]))
    assert len(bank) == 1  # track 2 unseen for more than 1 s
    _, rate = bank.update(np.array([1]), 0.5, np.array([0.5]))
    assert rate[0] == 0.0  # time went back: the track restarts
    value, rate = bank.update(np.array([5]), 0.6, np.array([np.nan]))
    assert np.isnan(value[0]) and rate[0] == 0.0 and len(bank) == 1
    with pytest.raises(ValueError, match='distinct'):
        bank.update(np.array([1, 1]), 0.7, np.array([0.0, 0.0]))


def test_a_jumping_track_reads_a_bounded_rate():
    """A tracker id switch (d jumps 1e6 m) gives at most the sanitiser's 10 m/s, finite."""
    bank = CausalKinematics()
    bank.update(np.array([1]), 0.0, np.array([2.0]), np.array([20.0]))
    vd, a = bank.update(np.array([1]), 0.1, np.array([1e6]), np.array([-1e6]))
    assert vd[0] == 10.0 and a[0] == -15.0


def test_input_modes():
    """Tracker mode keeps raw positions and reported speed; as-recorded is the smoothing."""
    traj = random_traffic(3)
    traj.v_raw = traj.v + 1.0
    tracker = apply_input_mode(traj, 'tracker')
    np.testing.assert_array_equal(tracker.d, traj.d)
    np.testing.assert_array_equal(tracker.v, traj.v_raw)
    np.testing.assert_array_equal(tracker.a, traj.a_raw)
    recorded = apply_input_mode(traj, 'as-recorded')
    np.testing.assert_array_equal(recorded.vd, smooth_kinematics(traj).vd)
    with pytest.raises(ValueError, match='unknown input mode'):
        apply_input_mode(traj, 'future')
    with pytest.raises(ValueError, match='positive'):
        RateFilterSettings(measurement_sd=0.0, rate_change_sd=1.0, initial_rate_sd=1.0)


def test_loader_input_mode(tmp_path):
    """The NGSIM reader in tracker mode is the raw read through the causal filter."""
    from lc_predictor.traffic import ngsim
    path = tmp_path / 'traffic.txt'
    ngsim.write_txt(random_traffic(4), path)
    raw = ngsim.read_txt(path, smooth=False)
    tracker = ngsim.read_txt(path, input_mode='tracker')
    np.testing.assert_array_equal(tracker.vd, causal_kinematics(raw).vd)
    np.testing.assert_array_equal(tracker.d, raw.d)
    assert np.abs(tracker.vd).max() > 0.05
    recorded = ngsim.read_txt(path, input_mode='as-recorded')
    np.testing.assert_array_equal(recorded.vd, ngsim.read_txt(path).vd)


def test_fill_causal_rates_replaces_only_what_the_tracker_did_not_send():
    """Object 1 sends its lateral speed, object 2 does not; neither sends acceleration."""
    from lc_predictor.traffic.tracked_objects import fill_causal_rates, ObjectFrame
    bank = CausalKinematics()
    for k in range(30):
        t = 0.1 * k
        frame = ObjectFrame(ids=[1, 2], is_host=[False, False], s=[0.0, 0.0],
                            d=[2.0 + 0.4 * t, 2.0 + 0.4 * t], v=[20.0 + 0.5 * t] * 2,
                            vd=[-3.0, 9.0], has_vd=[True, False], a=[0.0, 0.0],
                            has_a=[False, False], length=[4.5, 4.5], width=[1.8, 1.8],
                            lane=[1, 1])
        out = fill_causal_rates(frame, t, bank)
    assert out.vd[0] == -3.0 and out.vd[1] == pytest.approx(0.4, abs=0.02)
    np.testing.assert_allclose(out.a, 0.5, atol=0.02)
    assert out.has_vd.tolist() == [True, False]  # the flags still say what the tracker sent
