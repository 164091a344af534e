"""A recording fed to the adapter stage as a tracker sends it gives the tracker-mode rows."""

from lc_predictor.model.features import layout_features, row_features
from lc_predictor.model.sources import dataset_from_trajectories, row_lookup
from lc_predictor.stages import AdapterSettings, AdapterStage, EstimatorStage
from lc_predictor.traffic.causal_kinematics import apply_input_mode
from lc_predictor.traffic.tracked_objects import LaneGeometry, ObjectFrame
from lc_predictor.traffic.trajectories import Trajectories
import numpy as np


def tracker_objects(traj: Trajectories, rows: np.ndarray) -> ObjectFrame:
    """Return rows of a raw table as a tracker sends them: positions, speed, no lateral speed."""
    n = rows.size
    return ObjectFrame(ids=traj.vehicle_id[rows], is_host=np.zeros(n, bool), s=traj.s[rows],
                       d=traj.d[rows], v=traj.v_raw[rows], vd=np.full(n, 7.0),
                       has_vd=np.zeros(n, bool), a=traj.a_raw[rows], has_a=np.ones(n, bool),
                       length=traj.length[rows], width=traj.width[rows], lane=traj.lane[rows])


def online_rows(raw: Trajectories, lane_count: int, names: tuple[str, ...]):
    """Step the adapter and estimator stages (the nodes' core) over the frames of a raw table."""
    adapter = AdapterStage(AdapterSettings(LaneGeometry(lane_count=lane_count, ramp_lanes=0)))
    estimator = EstimatorStage()
    ids, frames, rows_out = [], [], []
    order = np.lexsort((raw.vehicle_id, raw.frame))
    for rows in np.split(order, np.flatnonzero(np.diff(raw.frame[order])) + 1):
        time_s = float(raw.time_s[rows[0]])
        adapted = adapter.step(tracker_objects(raw, rows), time_s)
        assert not adapted.events.dropped
        estimated = estimator.step(adapted.outputs[0].neighbourhoods, time_s).outputs[0]
        nbh = estimated.neighbourhoods
        ids.append(nbh.target_id)
        frames.append(nbh.frame)
        rows_out.append(row_features(nbh, estimated.characteristics, names))
    return np.concatenate(ids), np.concatenate(frames), np.concatenate(rows_out)


def check_equal(raw: Trajectories, lane_count: int) -> int:
    """Assert that every training window's last row equals the online row; return the count."""
    names = layout_features('P_C')
    data = dataset_from_trajectories(apply_input_mode(raw, 'tracker'), lane_count, 'P_C',
                                     lk_stride=1, min_steps=10, progress=False)
    ids, frames, online = online_rows(raw, lane_count, names)
    at = row_lookup(ids, frames, data.vehicle_id, data.end_frame)
    assert (at >= 0).all()
    np.testing.assert_array_equal(online[at], data.features[data.end_rows()])
    vd = online[at, names.index('target.vd')]
    assert np.abs(vd).max() > 0.2  # the filter really runs (the tracker sent none)
    return len(data)


def test_real_recording_frame_by_frame_equals_training_rows(shared_path):
    """On the shortest US-101 dev recording, online rows equal the training rows bit for bit."""
    shared_path('commonroad', 'commonroad_us101_dev.tar.xz')
    from lc_predictor.traffic.commonroad_import import load_dev_set
    recording = min(load_dev_set(smooth=False), key=lambda r: len(r.trajectories))
    assert check_equal(recording.trajectories, recording.lane_count) > 100


def synthetic_traffic(seed: int = 0) -> Trajectories:
    """Nine cars on three lanes for 6 s, two thirds of them drifting into the next lane."""
    rng = np.random.default_rng(seed)
    frames = np.arange(60)
    parts = []
    for k in range(9):
        lane0 = k % 3 + 1
        drift = (0.0, 0.06, -0.06)[k % 3] * (lane0 != 3 if k % 3 == 1 else lane0 != 1)
        d = (lane0 - 0.5) * 3.66 + drift * frames + rng.normal(0, 0.05, frames.size)
        lane = np.floor(d / 3.66).astype(int) + 1
        n = frames.size
        v = 22.0 + k + rng.normal(0, 0.1, n)
        parts.append(Trajectories(
            vehicle_id=np.full(n, 10 + k), frame=frames, time_s=frames * 0.1,
            s=25.0 * (k // 3) + np.cumsum(v) * 0.1, d=d, v=v, a=rng.normal(0, 0.2, n),
            length=np.full(n, 4.5), width=np.full(n, 1.8), lane=lane))
    return Trajectories.concatenate(parts)


def test_synthetic_traffic_with_lane_changes():
    """Drifting cars that change lanes: online rows equal training rows without ../shared."""
    assert check_equal(synthetic_traffic(), 3) > 100


def rows_by_frame(traj: Trajectories, input_mode: str):
    """Return the P_C rows (sensing, characteristics, lateral) of every target and frame."""
    from lc_predictor.estimation.characteristics import estimate_characteristics
    from lc_predictor.traffic.neighbourhood import build_neighbourhoods
    nbh = build_neighbourhoods(apply_input_mode(traj, input_mode), 3)
    rows = row_features(nbh, estimate_characteristics(nbh), layout_features('P_C'))
    order = np.lexsort((nbh.target_id, nbh.frame))
    return nbh.frame[order], rows[order]


def test_tracker_mode_features_never_see_the_future():
    """Changing every sample after frame 30 leaves all tracker-mode rows up to frame 30 equal."""
    traj = synthetic_traffic(1)
    later = traj.frame > 30
    changed = Trajectories(**{n: getattr(traj, n).copy() for n in Trajectories.column_names()})
    changed.d[later] += 0.8
    changed.s[later] += 3.0
    changed.v_raw[later] += 2.0
    for mode, equal in (('tracker', True), ('as-recorded', False)):
        frame, before = rows_by_frame(traj, mode)
        _, after = rows_by_frame(changed, mode)
        past = frame <= 30
        same = np.array_equal(before[past], after[past], equal_nan=True)
        assert same == equal, mode
        assert not np.array_equal(before[~past], after[~past], equal_nan=True)


def test_adapter_restarts_its_filters_when_time_goes_back():
    """A looping bag: the second pass gives the first pass's lateral speeds again."""
    rng = np.random.default_rng(1)
    adapter = AdapterStage(AdapterSettings(LaneGeometry(lane_count=3, ramp_lanes=0)))
    frame = np.arange(60)  # 6 s: going back further than the gate's loop-back limit
    d = 5.0 + 0.05 * frame + rng.normal(0, 0.03, frame.size)
    passes = []
    for ids in ([4, 5], [4]):  # vehicle 5 only in the first pass
        vd = []
        for k in frame:
            n = len(ids)
            objects = ObjectFrame(ids=ids, is_host=[False] * n, s=[10.0 * k] * n,
                                  d=[d[k]] * n, v=[20.0] * n, vd=[0.0] * n, has_vd=[False] * n,
                                  a=[0.0] * n, has_a=[True] * n, length=[4.5] * n,
                                  width=[1.8] * n, lane=[0] * n)
            for out in adapter.step(objects, 100.0 + 0.1 * k).outputs:
                vd.append(out.neighbourhoods.vd[0, 0])
        passes.append(vd)
    assert len(passes[1]) >= 55 and abs(passes[0][-1] - 0.5) < 0.2
    assert len(adapter.kinematics) == 1  # the restart dropped vehicle 5's state
    np.testing.assert_allclose(passes[1][-10:], passes[0][-10:], atol=1e-12)


def test_the_nodes_resampler_keeps_the_causal_rates_of_a_tracker_without_them():
    """On-grid input without lateral speed or acceleration: the same rates with the resampler."""
    from lc_predictor.road.resampling import GridResampler
    frame = np.arange(40)
    outputs = []
    for resampler in (None, GridResampler()):
        adapter = AdapterStage(AdapterSettings(LaneGeometry(lane_count=3, ramp_lanes=0)),
                               resampler=resampler)
        rows = []
        for k in frame:
            t = 0.1 * k
            objects = ObjectFrame(ids=[4], is_host=[False], s=[10.0 * t + 0.5 * t * t],
                                  d=[5.0 + 0.3 * t], v=[10.0 + t], vd=[0.0], has_vd=[False],
                                  a=[0.0], has_a=[False], length=[4.5], width=[1.8], lane=[0])
            for out in adapter.step(objects, 100.0 + t).outputs:
                rows.append((out.objects.vd[0], out.objects.a[0]))
        outputs.append(np.array(rows))
    plain, resampled = outputs
    assert abs(plain[-1, 0] - 0.3) < 0.05 and abs(plain[-1, 1] - 1.0) < 0.1  # filled causally
    np.testing.assert_allclose(resampled, plain[-len(resampled):], atol=1e-9)
