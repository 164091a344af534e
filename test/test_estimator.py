"""Tests of the history, the online estimators, the offline path and the I-80 pairs reader."""

from lc_predictor.estimation.characteristics import (car_following_step,
                                                     CharacteristicsTracker,
                                                     estimate_characteristics)
from lc_predictor.estimation.estimator import EstimatorConfig, OnlineIdmEstimator
from lc_predictor.estimation.history import VehicleHistory
from lc_predictor.estimation.idm import DEFAULT_PARAMETERS
from lc_predictor.estimation.least_squares import LeastSquaresIdmEstimator
from lc_predictor.estimation.replay import replay
from lc_predictor.estimation.synthetic import simulate
from lc_predictor.traffic.car_following_pairs import read_car_following_pairs
from lc_predictor.traffic.neighbourhood import build_neighbourhoods
from lc_predictor.traffic.trajectories import Trajectories
import numpy as np
import pytest

TRUTH = np.array([[1.4, 1.2, 4.0], [0.8, 2.0, 3.9], [2.2, 0.7, 4.1]])


@pytest.fixture(scope='module')
def constant_run():
    """Simulate three IDM followers with constant parameters."""
    steps = 200
    return simulate(np.broadcast_to(TRUTH, (steps, 3, 3)).copy(), seed=4)


def push_run(history, run, k, ids=None):
    """Push step k of a synthetic run into a history."""
    ids = np.arange(run.v.shape[1]) if ids is None else ids
    history.push(k, ids, run.v[k, ids], None, run.gap[k, ids], run.v_lead[k, ids],
                 np.ones(len(ids), bool))


def test_config_validate_names_the_range():
    """Raise ValueError naming the valid range."""
    with pytest.raises(ValueError, match=r'elite must be in \[1, population - 1\]'):
        EstimatorConfig(elite=30, population=30).validate()
    with pytest.raises(ValueError, match='ets_q'):
        OnlineIdmEstimator(EstimatorConfig(ets_q=2.5))
    EstimatorConfig().validate()


def test_history_windows_order_gaps_and_forward_difference():
    """Order windows oldest first, invalidate missing frames, derive a by forward difference."""
    h = VehicleHistory(window_steps=4, capacity=1)
    for frame, v in ((10, 5.0), (11, 6.0), (13, 8.0), (14, 8.5)):
        h.push(frame, np.array([7, 9]), np.array([v, v]), None, np.array([20.0, 20.0]),
               np.array([v, v]), np.array([True, False]))
    v, a, gap, v_lead, valid = h.windows(np.array([7, 9, 99]))
    np.testing.assert_allclose(v[0], [6.0, 0.0, 8.0, 8.5])  # frames 11..14, 12 missing
    # a of frame 11 needs frame 12 (missing), a of 13 = (8.5 - 8) / 0.1, a of 14 not known yet
    assert valid[0].tolist() == [False, False, True, False]
    assert a[0, 2] == pytest.approx(5.0)
    assert not valid[1].any() and not valid[2].any() and (v[2] == 0).all()
    assert len(h) == 2 and h.latest_frame == 14


def test_history_given_acceleration_time_stamps_and_stale_drop():
    """Accept times in seconds, drop stale vehicles and reuse their slots."""
    h = VehicleHistory(window_steps=3, capacity=1)
    for k in range(5):
        ids = np.arange(40) if k < 2 else np.arange(3)
        h.push(k * 0.1, ids, np.full(len(ids), 10.0), np.full(len(ids), 0.5),
               np.full(len(ids), 15.0), np.full(len(ids), 10.0), np.ones(len(ids), bool))
    _, a, _, _, valid = h.windows(np.array([0, 39]))
    assert valid[0].all() and (a[0] == 0.5).all() and not valid[1].any()
    dropped = h.drop_stale(0.4, max_age_s=0.2)
    assert sorted(dropped.tolist()) == list(range(3, 40)) and len(h) == 3
    capacity = h._frames.shape[0]
    h.push(5, np.arange(100, 137), np.zeros(37), None, np.zeros(37), np.zeros(37),
           np.zeros(37, bool))
    assert h._frames.shape[0] == capacity  # freed slots are reused: memory stays bounded


@pytest.mark.parametrize('estimator_class, clustering', [
    (OnlineIdmEstimator, True), (OnlineIdmEstimator, False), (LeastSquaresIdmEstimator, False)])
def test_recovers_constant_parameters(constant_run, estimator_class, clustering):
    """Recover T and a of noiseless IDM followers."""
    est = estimator_class(EstimatorConfig(use_clustering=clustering))
    r = constant_run
    result = replay(est, r.v, None, r.gap, r.v_lead, np.ones_like(r.v, bool))
    final = result.parameters[-1]
    np.testing.assert_allclose(final[:, 0], TRUTH[:, 0], atol=0.05)  # T
    np.testing.assert_allclose(final[:, 1], TRUTH[:, 1], rtol=0.15)  # a
    assert result.fitting_error[-1].max() < 0.01
    assert result.valid[-1].all() and not result.valid[:10].any()
    assert len(est) == 3


def test_bad_windows_keep_the_last_estimate_and_stay_finite(constant_run):
    """Keep the last estimate on NaN, overlap and standstill windows; defaults for new vehicles."""
    # every cycle judges its window (with a longer period a held vehicle repeats its last
    # due cycle, test_estimator_refit.py)
    est = OnlineIdmEstimator(EstimatorConfig(refit_period=1))
    r = constant_run
    h = VehicleHistory(30)
    for k in range(60):
        push_run(h, r, k)
        first = est.update(np.arange(3), *h.windows(np.arange(3)))
    assert first.valid.all()
    v, a, gap, v_lead, valid = h.windows(np.arange(3))
    v[0], gap[1] = np.nan, -1.0  # NaN speeds; overlap
    v[2] = 0.0  # standstill
    est_bad = est.update(np.arange(3), v, a, gap, v_lead, valid)
    assert not est_bad.valid.any()
    np.testing.assert_array_equal(est_bad.parameters(), first.parameters())
    assert (est_bad.cluster_index == -1).all()
    for field in ('time_headway', 'max_acceleration', 'exponent', 'fitting_error'):
        assert np.isfinite(getattr(est_bad, field)).all()
    fresh = est.update(np.array([50]), *[np.zeros((1, 30))] * 4, np.zeros((1, 30), bool))
    np.testing.assert_array_equal(fresh.parameters()[0], DEFAULT_PARAMETERS)
    assert not fresh.valid[0] and fresh.window_length[0] == 0
    params, known = est.parameters(np.array([0, 50, 77]))
    assert known.tolist() == [True, False, False]
    np.testing.assert_array_equal(params[2], DEFAULT_PARAMETERS)
    est.forget(np.array([0, 50]))
    assert len(est) == 2 and not est.parameters(np.array([0]))[1][0]


def test_update_rejects_bad_shapes_and_repeated_ids():
    """Raise ValueError on wrong shapes and repeated ids."""
    est = OnlineIdmEstimator(EstimatorConfig())
    z = np.zeros((2, 30))
    with pytest.raises(ValueError, match='shape'):
        est.update(np.arange(2), z[:, :5], z, z, z, z.astype(bool))
    with pytest.raises(ValueError, match='distinct'):
        est.update(np.array([1, 1]), z, z, z, z, z.astype(bool))


def test_estimate_characteristics_on_a_hand_built_road(constant_run):
    """Replay a hand-built road: T recovered, free road invalid, missing lane 0."""
    r = constant_run
    steps = 120
    k = np.arange(steps)
    length = 4.5
    # vehicle 1 leads in lane 2, vehicle 2 follows it as IDM with TRUTH[0]; vehicle 3 is
    # alone in lane 1 (the left lane of the followers, so they have a left neighbour)
    columns = []
    for vid, s, v, lane in ((1, r.s_lead_rear[:steps, 0] + length, r.v_lead[:steps, 0], 2),
                            (2, r.s[:steps, 0], r.v[:steps, 0], 2),
                            (3, r.s[:steps, 0] + 8.0, np.full(steps, 12.0), 1)):
        columns.append({'vehicle_id': np.full(steps, vid), 'frame': k, 'time_s': k * 0.1,
                        's': s, 'd': 0.0, 'v': v, 'a': 0.0, 'length': length, 'width': 1.8,
                        'lane': lane})
    traj = Trajectories(**{name: np.concatenate([np.broadcast_to(c[name], (steps,))
                                                 for c in columns]) for name in columns[0]})
    nbh = build_neighbourhoods(traj, lane_count=2)
    out = estimate_characteristics(nbh, EstimatorConfig())
    assert out.time_headway.shape == (len(nbh),)
    follower = nbh.target_id == 2
    last = np.flatnonzero(follower)[-1]
    assert out.idm_valid[last] and out.time_headway[last] == pytest.approx(1.4, abs=0.05)
    assert not out.idm_valid[nbh.target_id == 1].any()  # free road: never a window
    assert not out.right_valid[follower].any() and (out.incentive_right[follower] == 0).all()
    assert out.left_valid[follower].all()
    for name in out.__dataclass_fields__:
        assert np.isfinite(getattr(out, name)).all(), name


def test_read_real_pairs(shared_path):
    """Read the real I-80 pairs with the documented gap and forward difference."""
    path = shared_path('ngsim', 'i80_0400_0415_car_following_pairs.csv')
    pairs = read_car_following_pairs(path)
    assert len(pairs) == 48176 and pairs.pair_count == 100
    first = np.flatnonzero(np.asarray(pairs.pair_names)[pairs.pair] == '47-39')[0]
    assert pairs.gap[first] == pytest.approx(37.21 - 4.82 - 22.16)
    assert pairs.a[first] == pytest.approx((3.76 - 3.64) / 0.1)
    last_rows = np.flatnonzero(np.r_[pairs.pair[1:] != pairs.pair[:-1], True])
    assert not pairs.valid[last_rows].any()
    assert (pairs.step_of_row()[last_rows] >= 299).all()  # pairs last 30-74 s


def test_implausible_values_are_unusable_not_overflowing():
    """Leave absurd but finite values out of the window instead of overflowing."""
    est = OnlineIdmEstimator(EstimatorConfig(min_valid_steps=1))
    v = np.full((2, 30), 10.0)
    v[0] = 1e300
    gap = np.full((2, 30), 20.0)
    gap[1] = 1e-300
    out = est.update(np.arange(2), v, np.zeros((2, 30)), gap, v, np.ones((2, 30), bool))
    assert not out.valid.any() and (out.window_length == 0).all()
    assert np.isfinite(out.parameters()).all() and np.isfinite(out.fitting_error).all()


def test_tracker_step_takes_one_frame(constant_run):
    """Reject rows of several frames in one tracker step; track vehicles across steps."""
    r = constant_run
    columns = {'vehicle_id': np.array([1, 2, 1, 2]), 'frame': np.array([0, 0, 1, 1]),
               'time_s': np.array([0.0, 0.0, 0.1, 0.1]),
               's': np.r_[r.s_lead_rear[0, 0] + 4.5, r.s[0, 0], r.s_lead_rear[1, 0] + 4.5,
                          r.s[1, 0]],
               'd': 0.0, 'v': np.r_[r.v_lead[0, 0], r.v[0, 0], r.v_lead[1, 0], r.v[1, 0]],
               'a': 0.0, 'length': 4.5, 'width': 1.8, 'lane': 1}
    traj = Trajectories(**{k: np.broadcast_to(v, (4,)) for k, v in columns.items()})
    nbh = build_neighbourhoods(traj, lane_count=1)
    tracker = CharacteristicsTracker(EstimatorConfig())
    with pytest.raises(ValueError, match='one frame'):
        tracker.step(nbh)
    first = tracker.step(nbh.select(nbh.frame == 0))
    assert len(tracker) == 0  # the frame's fit is pending until fit_pending or the next step
    tracker.fit_pending()
    assert len(tracker) == 2 and not first.idm_valid.any()
    assert not first.left_valid.any() and not first.right_valid.any()


def test_fit_after_output_gives_the_same_characteristics_called_or_not(constant_run):
    """fit_pending after each step (the nodes) or never (training data): same rows; T lags."""
    r, steps = constant_run, 80
    k = np.repeat(np.arange(steps), 3)
    j = np.tile(np.arange(3), steps)  # follower j behind leader 10 + j in lane j + 1
    lead = {'vehicle_id': 10 + j, 's': r.s_lead_rear[k, j] + 4.5, 'v': r.v_lead[k, j]}
    own = {'vehicle_id': j, 's': r.s[k, j], 'v': r.v[k, j]}
    columns = {name: np.r_[lead[name], own[name]] for name in lead}
    columns.update(frame=np.r_[k, k], time_s=np.r_[k, k] * 0.1, d=np.r_[j, j] * 3.5 + 1.75,
                   lane=np.r_[j, j] + 1, a=0.0, length=4.5, width=1.8)
    traj = Trajectories(**{n: np.broadcast_to(v, (6 * steps,)) for n, v in columns.items()})
    nbh = build_neighbourhoods(traj, lane_count=3)
    frames = np.unique(nbh.frame)
    called, skipped = CharacteristicsTracker(), CharacteristicsTracker()
    direct = OnlineIdmEstimator(EstimatorConfig())
    history = VehicleHistory(EstimatorConfig().window_steps)
    fits = {}
    for f in frames:
        rows = nbh.select(nbh.frame == f)
        a, b = called.step(rows), skipped.step(rows)
        called.fit_pending()
        for name in a.__dataclass_fields__:
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
        ids = rows.ids[:, 0]
        gap, v_lead, valid = car_following_step(rows)
        history.push(int(f), ids, rows.v[:, 0], None, gap, v_lead, valid)
        previous = fits.get(int(f) - 1)
        if previous is not None:  # published T is the memory after the previous frame's fit
            expected = dict(zip(previous.vehicle_id.tolist(), previous.driver[:, 0]))
            got = [expected.get(i) for i in ids.tolist()]
            keep = [g is not None for g in got]
            np.testing.assert_array_equal(a.time_headway[keep], np.array(got)[keep])
        fits[int(f)] = direct.update(ids, *history.windows(ids, int(f)),
                                     history.observed(ids, int(f)), frame=int(f))
    assert any(e.driver_valid.any() for e in fits.values())


def test_clustering_follows_a_regime_change_beyond_the_bounds():
    """Follow T from 1.0 to 2.6 s (outside c*'s bounds) with probe + window, lag without."""
    steps = 360
    truth = np.tile([1.0, 1.0, 4.0], (steps, 2, 1))
    truth[steps // 2:, :, 0] = 2.6  # above 1.45 * 1.0: outside the bounds around the old c*
    run = simulate(truth, seed=2)
    ones = np.ones_like(run.v, dtype=bool)
    final_t = {}
    for probe, memory in ((True, 7), (False, 0)):
        # the polish searches the hard bounds and would escape the trap this test shows
        config = EstimatorConfig(seed=1, ets_probe=probe, ets_memory=memory,
                                 polish_iterations=0)
        result = replay(OnlineIdmEstimator(config), run.v, None, run.gap, run.v_lead, ones)
        final_t[probe] = np.median(result.parameters[-40:, :, 0])
    assert final_t[True] == pytest.approx(2.6, abs=0.15)
    assert abs(final_t[False] - 2.6) > abs(final_t[True] - 2.6) + 0.2


@pytest.mark.parametrize('frame_given, settle_steps', [(True, 1), (False, 3)])
def test_a_vehicles_estimates_do_not_depend_on_other_vehicles(frame_given, settle_steps):
    """
    Another vehicle appearing, leaving or moving by 1 um leaves a vehicle's estimates unchanged.

    Bit for bit, with the frame given or counted per vehicle, also with settled vehicles (which
    evolve a subset); the same seed repeats the run, another seed does not.
    """
    steps = 50
    truth = np.tile([1.4, 1.2, 4.0], (steps, 4, 1))
    truth[:, 1] = [0.9, 1.8, 4.0]
    run = simulate(truth, seed=3)
    ones = np.ones(4, dtype=bool)

    def estimates(seed, changed):
        est = OnlineIdmEstimator(EstimatorConfig(seed=seed, settle_steps=settle_steps,
                                                 settle_std_s=10.0))
        history = VehicleHistory(30)
        kept = {0: [], 1: []}
        for k in range(steps):
            ids = np.arange(4)
            gap, v = run.gap[k].copy(), run.v[k].copy()
            if changed:
                ids = np.array([3, 1, 2, 0]) if 20 <= k < 35 else np.array([2, 1, 0])
                gap[2] += 1e-6
                v[2] -= 1e-6
            history.push(k, ids, v[ids], None, gap[ids], run.v_lead[k, ids], ones[ids])
            out = est.update(ids, *history.windows(ids, k), history.observed(ids, k),
                             frame=k if frame_given else None)
            for vid in kept:
                row = int(np.flatnonzero(ids == vid)[0])
                kept[vid].append([out.parameters()[row], out.fitting_error[row],
                                  out.driver[row], out.driver_std[row], out.validity[row]])
        return {vid: [np.hstack(step) for step in rows] for vid, rows in kept.items()}

    reference = estimates(1, False)
    for vid in (0, 1):
        assert np.isfinite(np.array(reference[vid])).all()
    np.testing.assert_array_equal(np.array(estimates(1, False)[0]), np.array(reference[0]))
    other = estimates(1, True)
    for vid in (0, 1):
        np.testing.assert_array_equal(np.array(other[vid]), np.array(reference[vid]))
    assert not np.array_equal(np.array(estimates(2, False)[0]), np.array(reference[0]))
