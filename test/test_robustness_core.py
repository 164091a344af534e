"""
Fuzz tests of the core entry points (no rclpy): bad input never raises, outputs stay finite.

Each test feeds hypothesis-generated input (NaN and inf states, negative or huge speeds,
duplicate ids, lanes out of range, empty arrays, stamps that go backwards or jump forward) to
one entry point and checks the documented behaviour: no exception escapes except the documented
ValueError for programming errors (mismatched shapes), every output is finite and bad vehicles
are dropped or flagged invalid.
"""

from __future__ import annotations

from hypothesis import given, HealthCheck, settings, strategies as st
from lc_predictor.bag.convert import read_bag, write_traffic_bag
from lc_predictor.bag.errors import BagError
from lc_predictor.estimation.characteristics import estimate_characteristics
from lc_predictor.estimation.estimator import EstimatorConfig, OnlineIdmEstimator
from lc_predictor.estimation.history import VehicleHistory
from lc_predictor.estimation.idm import LOWER_BOUNDS, UPPER_BOUNDS
from lc_predictor.estimation.mobil import mobil_incentives
from lc_predictor.model.checkpoint import load_checkpoint, ModelError
from lc_predictor.model.checkpoint import save_checkpoint
from lc_predictor.model.features import layout_features, row_features
from lc_predictor.model.inference import Predictor
from lc_predictor.model.online import FeatureHistory
from lc_predictor.traffic import ngsim
from lc_predictor.traffic.neighbourhood import build_neighbourhoods, NUM_SLOTS, TARGET
from lc_predictor.traffic.tracked_objects import (LaneGeometry, MAX_SPEED_MPS, ObjectFrame,
                                                  sanitize_objects, to_trajectories)
from lc_predictor.traffic.trajectories import Trajectories
import numpy as np
import pytest
import torch

FUZZ = settings(max_examples=40, deadline=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                       HealthCheck.function_scoped_fixture])

# Floats a broken tracker may send: NaN, inf, huge, negative, and ordinary values.
BAD_FLOATS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.sampled_from([0.0, -1.0, -0.5, 1e-300, 1e300, -1e300, 91.0, 1e7, 1.1e7]),
    st.floats(-50.0, 200.0))
GOOD_SPEED = st.floats(0.0, 40.0)
SMALL_CONFIG = EstimatorConfig(window_steps=10, population=6, generations=2, min_valid_steps=3)


def _all_finite(obj: object) -> bool:
    """Return whether every float array field of a dataclass is finite (``ad`` may be NaN)."""
    def ok(name: str, v: np.ndarray) -> bool:
        v = np.asarray(v, dtype=np.float64)
        return bool(np.isfinite(v).all() if name != 'ad' else (~np.isinf(v)).all())
    return all(ok(name, v) for name, v in vars(obj).items()
               if isinstance(v, np.ndarray) and v.dtype.kind in 'fiub')


@st.composite
def object_frames(draw, max_objects: int = 25) -> ObjectFrame:
    """Draw one tracker message's objects, many of them broken."""
    n = draw(st.integers(0, max_objects))
    floats = st.lists(BAD_FLOATS, min_size=n, max_size=n)
    ids = draw(st.lists(st.integers(0, 12), min_size=n, max_size=n))  # duplicates likely
    return ObjectFrame(
        ids=ids, is_host=draw(st.lists(st.booleans(), min_size=n, max_size=n)),
        s=draw(floats),
        d=draw(st.lists(st.one_of(BAD_FLOATS, st.floats(-5.0, 30.0)), min_size=n, max_size=n)),
        v=draw(floats), vd=draw(floats),
        has_vd=draw(st.lists(st.booleans(), min_size=n, max_size=n)),
        a=draw(floats), has_a=draw(st.lists(st.booleans(), min_size=n, max_size=n)),
        length=draw(floats), width=draw(floats),
        lane=draw(st.lists(st.integers(0, 255), min_size=n, max_size=n)))


@FUZZ
@given(frame=object_frames(), lane_count=st.integers(1, 8), ramp=st.integers(0, 2),
       time_s=st.floats(-1e6, 1e9))
def test_sanitize_and_neighbourhoods_never_raise_and_stay_finite(
        frame, lane_count, ramp, time_s):
    geometry = LaneGeometry(lane_count=lane_count, ramp_lanes=ramp)
    clean, report = sanitize_objects(frame, geometry)
    assert report.received == len(frame) == report.kept + report.total_dropped
    assert len(clean) == report.kept
    assert np.unique(clean.ids).size == len(clean)
    assert ((clean.lane >= 1) & (clean.lane <= geometry.max_lane)).all()
    assert ((clean.v >= 0.0) & (clean.v <= MAX_SPEED_MPS)).all()
    assert _all_finite(clean)
    if report.total_dropped:
        assert str(report.total_dropped) in report.describe()
    traj = to_trajectories(clean, time_s)
    nbh = build_neighbourhoods(traj, lane_count, target_ids=clean.ids[~clean.is_host])
    assert _all_finite(nbh)
    assert nbh.present[:, TARGET].all()
    assert set(nbh.ids[nbh.present].tolist()) <= set(clean.ids.tolist())
    assert not set(nbh.target_id.tolist()) & set(clean.ids[clean.is_host].tolist())


def test_two_thousand_objects_in_one_frame():
    rng = np.random.default_rng(3)
    n = 2000
    ids = rng.permutation(10_000)[:n]
    frame = ObjectFrame(ids=ids, is_host=np.zeros(n, bool), s=rng.uniform(0, 5000, n),
                        d=rng.uniform(0, 6 * 3.66, n), v=rng.uniform(0, 35, n), vd=np.zeros(n),
                        has_vd=np.zeros(n, bool), a=np.zeros(n), has_a=np.zeros(n, bool),
                        length=np.full(n, 4.5), width=np.full(n, 1.8), lane=np.zeros(n))
    clean, report = sanitize_objects(frame, LaneGeometry(lane_count=6, ramp_lanes=0))
    assert report.kept == n and report.lane_derived == n
    nbh = build_neighbourhoods(to_trajectories(clean, 12.3), 6)
    assert len(nbh) == n and _all_finite(nbh)


def test_object_frame_with_mismatched_columns_is_a_value_error():
    with pytest.raises(ValueError, match='entries'):
        ObjectFrame(ids=[1, 2], is_host=[False], s=[0.0], d=[0.0], v=[0.0], vd=[0.0],
                    has_vd=[False], a=[0.0], has_a=[False], length=[4.0], width=[2.0], lane=[1])


@FUZZ
@given(data=st.data(), n=st.integers(0, 6))
def test_estimator_update_is_finite_and_flags_unusable_windows(data, n):
    w = SMALL_CONFIG.window_steps
    estimator = OnlineIdmEstimator(SMALL_CONFIG)
    ids = np.array(data.draw(st.lists(st.integers(0, 10**12), min_size=n, max_size=n,
                                      unique=True)), dtype=np.int64)
    for _ in range(data.draw(st.integers(1, 3))):
        arrays = [np.array(data.draw(st.lists(st.one_of(BAD_FLOATS, GOOD_SPEED), min_size=n * w,
                                              max_size=n * w))).reshape(n, w)
                  for _ in range(4)]
        valid = np.array(data.draw(st.lists(st.booleans(), min_size=n * w, max_size=n * w)),
                         dtype=bool).reshape(n, w)
        estimate = estimator.update(ids, *arrays, valid)
        assert _all_finite(estimate)
        params = estimate.parameters()
        assert (params >= LOWER_BOUNDS - 1e-9).all() and (params <= UPPER_BOUNDS + 1e-9).all()
        assert (estimate.window_length[estimate.valid] >= SMALL_CONFIG.min_valid_steps).all()
        assert not estimate.valid[estimate.window_length < SMALL_CONFIG.min_valid_steps].any()


def test_estimator_refuses_programming_errors_with_value_error():
    estimator = OnlineIdmEstimator(SMALL_CONFIG)
    ok = np.ones((2, SMALL_CONFIG.window_steps))
    with pytest.raises(ValueError, match='shape'):
        estimator.update(np.array([1, 2]), ok[:, :-1], ok, ok, ok, ok.astype(bool))
    with pytest.raises(ValueError, match='distinct'):
        estimator.update(np.array([1, 1]), ok, ok, ok, ok, ok.astype(bool))
    empty = estimator.update(np.zeros(0, np.int64), *(np.zeros((0, 10)),) * 4,
                             np.zeros((0, 10), bool))
    assert len(empty.vehicle_id) == 0


@FUZZ
@given(steps=st.lists(st.tuples(st.integers(-50, 10**6),
                                st.lists(st.integers(0, 5), max_size=5, unique=True),
                                BAD_FLOATS), min_size=1, max_size=25))
def test_history_with_stamps_backwards_and_jumps_feeds_the_estimator_finite(steps):
    """Frames go back (a bag that loops) and jump forward; windows stay usable."""
    w = SMALL_CONFIG.window_steps
    history = VehicleHistory(w)
    estimator = OnlineIdmEstimator(SMALL_CONFIG)
    for frame, ids, value in steps:
        ids = np.array(ids, dtype=np.int64)
        n = ids.size
        history.push(frame, ids, np.full(n, value), None, np.full(n, 20.0), np.full(n, value),
                     np.ones(n, bool))
        windows = history.windows(ids, frame)
        assert all(x.shape == (n, w) for x in windows)
        assert _all_finite(estimator.update(ids, *windows))
        estimator.forget(history.drop_stale(frame, 1.0))
    assert len(history) <= 6 and len(estimator) <= 6


@st.composite
def slot_arrays(draw):
    """Draw (N, 7) neighbourhood slot arrays with broken values."""
    n = draw(st.integers(0, 5))
    size = n * NUM_SLOTS

    def table(elements):
        return np.array(draw(st.lists(elements, min_size=size, max_size=size)),
                        dtype=np.float64).reshape(n, NUM_SLOTS)

    present = np.array(draw(st.lists(st.booleans(), min_size=size, max_size=size)),
                       dtype=bool).reshape(n, NUM_SLOTS)
    if n:
        present[:, TARGET] = True
    params = np.array(draw(st.lists(st.one_of(BAD_FLOATS, st.floats(0.1, 9.0)),
                                    min_size=size * 3, max_size=size * 3))).reshape(n, 7, 3)
    flags = st.lists(st.booleans(), min_size=n, max_size=n)
    return (table(BAD_FLOATS), table(BAD_FLOATS), table(BAD_FLOATS), present,
            np.array(draw(flags), bool), np.array(draw(flags), bool), params)


@FUZZ
@given(arrays=slot_arrays())
def test_mobil_incentives_are_finite_and_missing_lanes_invalid(arrays):
    s, v, length, present, left, right, params = arrays
    result = mobil_incentives(s, v, length, present, left, right, params)
    assert _all_finite(result)
    assert not result.left_valid[~left].any() and not result.right_valid[~right].any()
    assert (result.left[~result.left_valid] == 0).all()
    assert not (result.safe_left & ~result.left_valid).any()


@st.composite
def traffic_runs(draw):
    """Draw a short multi-frame table: ids swap, frames repeat per vehicle never, gaps in time."""
    frames = sorted(set(draw(st.lists(st.integers(0, 3000), min_size=1, max_size=12))))
    columns = {name: [] for name in ('vehicle_id', 'frame', 's', 'v', 'lane')}
    for frame in frames:
        ids = draw(st.lists(st.integers(1, 6), min_size=0, max_size=6, unique=True))
        for vid in ids:
            columns['vehicle_id'].append(vid)
            columns['frame'].append(frame)
            columns['s'].append(draw(st.floats(-1e6, 1e6)))
            columns['v'].append(draw(st.floats(0.0, 90.0)))
            columns['lane'].append(draw(st.integers(0, 7)))
    n = len(columns['frame'])
    return Trajectories(time_s=np.asarray(columns['frame']) * 0.1, d=np.zeros(n), a=np.zeros(n),
                        length=np.full(n, 4.5), width=np.full(n, 1.8), **columns)


@FUZZ
@given(traj=traffic_runs())
def test_estimate_characteristics_over_swapping_ids_and_time_gaps_is_finite(traj):
    nbh = build_neighbourhoods(traj, 6)
    chars = estimate_characteristics(nbh, SMALL_CONFIG)
    assert _all_finite(chars)
    assert all(getattr(chars, name).shape == (len(nbh),) for name in vars(chars))
    assert not chars.idm_valid[chars.window_length < SMALL_CONFIG.min_valid_steps].any()
    rows = row_features(nbh, chars, layout_features('P_A'))
    assert rows.shape == (len(nbh), 25)


@FUZZ
@given(pushes=st.lists(st.tuples(st.integers(-100, 10**7),
                                 st.lists(st.integers(0, 4), max_size=6)),
                       min_size=1, max_size=30))
def test_feature_history_bounded_under_jumps_and_duplicate_ids(pushes):
    history = FeatureHistory(n_features=2, steps=5, max_gap_frames=2)
    for frame, ids in pushes:
        ids = np.array(ids, dtype=np.int64)
        history.push(frame, ids, np.full((ids.size, 2), float(frame)))
        windows, length = history.windows(ids)
        assert windows.shape == (ids.size, 5, 2)
        assert ((length >= 1) & (length <= 5)).all()
        history.drop_stale(frame, 20)
        assert len(history) <= 5


@pytest.fixture(scope='module')
def predictor(tiny_model_path) -> Predictor:
    """Return an untrained but well-formed P_A model (the node's default layout)."""
    return Predictor.from_checkpoint(tiny_model_path)


@FUZZ
@given(data=st.data(), n=st.integers(0, 4), steps=st.integers(1, 30))
def test_predict_is_a_finite_distribution_for_any_input(predictor, data, n, steps):
    size = n * steps * 25
    windows = np.array(data.draw(st.lists(BAD_FLOATS, min_size=size, max_size=size)),
                       dtype=np.float64).reshape(n, steps, 25)
    length = np.array(data.draw(st.lists(st.integers(1, steps), min_size=n, max_size=n)))
    with np.errstate(over='ignore'):
        p = predictor.predict(windows, length)
    assert p.shape == (n, 3) and np.isfinite(p).all()
    np.testing.assert_allclose(p.sum(axis=1), 1.0, atol=1e-6)


def test_predict_refuses_bad_lengths_and_shapes(predictor):
    with pytest.raises(ValueError, match='history_length'):
        predictor.predict(np.zeros((1, 30, 25)), np.array([0]))
    with pytest.raises(ValueError, match='steps'):
        predictor.predict(np.zeros((1, 31, 25)))
    with pytest.raises(ModelError, match='features'):
        predictor.predict(np.zeros((1, 30, 24)))


def test_missing_truncated_and_foreign_checkpoints_name_the_file(tmp_path, predictor):
    good = tmp_path / 'good.pt'
    save_checkpoint(good, predictor.loaded)
    truncated = tmp_path / 'truncated.pt'
    truncated.write_bytes(good.read_bytes()[:2000])
    foreign = tmp_path / 'foreign.pt'
    torch.save({'weights': torch.zeros(3)}, foreign)
    for path in (tmp_path / 'missing.pt', truncated, foreign, tmp_path):
        with pytest.raises(ModelError) as info:
            load_checkpoint(path)
        assert str(path) in str(info.value)


def _tiny_traffic() -> Trajectories:
    n = 20
    return Trajectories(vehicle_id=np.arange(n) % 4, frame=np.arange(n) // 4,
                        time_s=(np.arange(n) // 4) * 0.1, s=np.arange(n, dtype=float),
                        d=np.full(n, 1.8), v=np.full(n, 10.0), a=np.zeros(n),
                        length=np.full(n, 4.5), width=np.full(n, 1.8), lane=np.ones(n))


def test_missing_truncated_and_garbage_bags_raise_bag_error_naming_the_file(tmp_path):
    good = tmp_path / 'good'
    write_traffic_bag(good, _tiny_traffic())
    assert len(list(read_bag(good))) == 5
    mcap = next(good.glob('*.mcap'))
    truncated = tmp_path / 'truncated'
    truncated.mkdir()
    (truncated / 'metadata.yaml').write_bytes((good / 'metadata.yaml').read_bytes())
    (truncated / mcap.name).write_bytes(mcap.read_bytes()[:len(mcap.read_bytes()) // 2])
    garbage = tmp_path / 'garbage'
    garbage.mkdir()
    (garbage / 'metadata.yaml').write_text('rosbag2_bagfile_information: [unclosed\n')
    for path in (tmp_path / 'missing', truncated, garbage):
        with pytest.raises(BagError) as info:
            list(read_bag(path))
        assert str(path) in str(info.value)
        assert '\n' not in str(info.value)


@FUZZ
@given(text=st.text(alphabet='0123456789.- \nabcE+', max_size=400))
def test_ngsim_reader_raises_only_its_format_error(tmp_path, text):
    path = tmp_path / 'fuzz.txt'
    path.write_text(text)
    try:
        traj = ngsim.read_txt(path, smooth=False)
    except ngsim.NgsimFormatError as err:
        assert str(path) in str(err)
    else:
        assert np.isfinite(traj.s).all() or len(traj) == 0
