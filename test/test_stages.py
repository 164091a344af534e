"""
The per-frame core (lc_predictor.stages): time rules, target selection, pairing, history rule.

Each test drives the stage objects directly (no ROS), as nodes, offline pipeline and dataset
builder do.
"""

from dataclasses import fields

from lc_predictor.estimation.estimator import EstimatorConfig
from lc_predictor.model.dataset import padded_windows
from lc_predictor.model.inference import Predictor
from lc_predictor.model.online import FeatureHistory
from lc_predictor.stages import (AdapterSettings, AdapterStage, Admitted, as_arrays,
                                 EstimatorSettings, EstimatorStage, Events, from_message_values,
                                 PipelineStage, PredictorSettings, PredictorStage, TimeGate)
from lc_predictor.stages import time_gate
from lc_predictor.stages.adapter import NO_HOST
from lc_predictor.stages.estimator import DUPLICATE_TARGET, estimate_table, RESET
from lc_predictor.stages.predictor import NO_CHARACTERISTICS
from lc_predictor.traffic.neighbourhood import Neighbourhoods
from lc_predictor.traffic.tracked_objects import LaneGeometry, ObjectFrame
import numpy as np
import pytest

FAST = EstimatorSettings(EstimatorConfig(population=6, generations=1))
GEOMETRY = LaneGeometry(lane_count=3, ramp_lanes=0)


def _scene(k: int, ids=(1, 2, 3, 4), host: int | None = None) -> ObjectFrame:
    """Return four cars in three lanes at step k (10 Hz, 20 m/s); ``host`` marks one as host."""
    ids = np.asarray(ids)
    n = ids.size
    s = 100.0 + 2.0 * k + 25.0 * np.arange(n)
    lane = np.arange(n) % 3 + 1
    return ObjectFrame(ids=ids, is_host=ids == host, s=s, d=(lane - 0.5) * 3.66,
                       v=np.full(n, 20.0), vd=np.zeros(n), has_vd=np.ones(n, bool),
                       a=np.zeros(n), has_a=np.ones(n, bool), length=np.full(n, 4.5),
                       width=np.full(n, 1.8), lane=lane)


@pytest.fixture(scope='module')
def model(tiny_model_path) -> Predictor:
    return Predictor.from_checkpoint(tiny_model_path)


def _pipeline(model) -> PipelineStage:
    return PipelineStage(model, AdapterSettings(GEOMETRY), FAST,
                         PredictorSettings(min_history_steps=1))


@pytest.mark.parametrize('offset_s', [3.0, -3.0])
def test_one_stray_stamp_costs_only_its_own_message(model, offset_s):
    pipeline = _pipeline(model)
    answered, dropped = [], []
    for k in range(40):
        stamps = [100.0 + 0.1 * k]
        if k == 20:
            stamps.append(100.0 + 0.1 * k + 0.05 + offset_s)  # the stray, between two frames
        for t in stamps:
            result = pipeline.step(_scene(k), t)
            answered += [round(out.time_s, 3) for out in result.outputs]
            dropped.append(sum(result.events.dropped.values()))
    assert answered == [round(100.0 + 0.1 * k, 3) for k in range(40)]  # every frame, in order
    assert sum(dropped) == 1  # the stray itself, counted
    reason = time_gate.STRAY if offset_s > 0 else time_gate.LATE
    lengths = [out.predictor.history_length.tolist() for out in
               pipeline.step(_scene(40), 104.0).outputs]
    assert lengths == [[30] * 4]  # no history restarted by the stray
    assert pipeline.estimator.resets == 0
    gate = TimeGate()
    gate.admit(1.0, None)
    gate.admit(1.0 + offset_s, None)
    _, events = gate.admit(1.1, None)
    assert dict(events.dropped) == ({reason: 1} if offset_s > 0 else {})


def test_gate_confirms_a_loop_back_and_a_real_gap_and_drops_a_far_stray():
    gate = TimeGate()
    out, dropped = [], []
    for t in (50.0, 50.1, 50.2, 20.0, 50.3, 1.0, 1.1, 1.2, 60.0, 60.1):  # 20.0: a far stray
        admitted, events = gate.admit(t, t)
        dropped += list(events.dropped.elements())
        out += [(m.time_s, m.restart) for m in admitted]
    assert [t for t, _ in out] == [50.0, 50.1, 50.2, 50.3, 1.0, 1.1, 1.2, 60.0, 60.1]
    assert [t for t, restart in out if restart] == [1.0]
    assert dropped == [time_gate.STRAY]
    _, events = gate.admit(60.1, None)
    assert events.dropped == {time_gate.DUPLICATE: 1}


def test_estimator_resets_only_on_confirmed_jumps_and_drops_duplicate_targets():
    adapter = AdapterStage(AdapterSettings(GEOMETRY))
    stage = EstimatorStage(FAST)

    def nbh(k, t):
        (out,) = adapter.process(Admitted(t, _scene(k)), Events())
        return out.neighbourhoods

    for k in range(5):
        stage.step(nbh(k, 10.0 + 0.1 * k), 10.0 + 0.1 * k)
    result = stage.step(nbh(5, 9.0), 9.0)  # a late stamp: dropped, no reset
    assert not result.outputs and result.events.dropped == {time_gate.LATE: 1}
    assert stage.resets == 0
    rows = nbh(6, 10.5)
    doubled = rows.select(np.array([0, 0, 1, 2, 3]))
    result = stage.step(doubled, 10.5)
    assert result.events.dropped == {DUPLICATE_TARGET: 1}
    assert result.outputs[0].vehicle_ids.tolist() == [1, 2, 3, 4]
    stage.step(nbh(0, 30.0), 30.0)  # 19.5 s ahead: held
    result = stage.step(nbh(1, 30.1), 30.1)  # confirmed: a real gap beyond reset_after_gap_s
    assert [out.reset for out in result.outputs] == [True, False]
    assert result.events.noted[RESET] == 1 and stage.resets == 1


def test_host_range_selects_targets_near_the_host_only():
    settings = AdapterSettings(GEOMETRY, 'host_range', target_range_m=30.0)
    stage = AdapterStage(settings)
    objects = _scene(0, ids=(1, 2, 3, 4), host=2)  # s = 100, 125, 150, 175
    out = stage.step(objects, 1.0).outputs[0]
    assert out.neighbourhoods.target_id.tolist() == [1, 3]  # within 30 m, host excluded
    assert 2 in out.neighbourhoods.ids[:, 1:].ravel().tolist()  # the host is traffic
    result = stage.step(_scene(1), 1.1)  # no host object: no targets, counted
    assert len(result.outputs[0].neighbourhoods) == 0
    assert result.events.dropped == {NO_HOST: 1}
    everyone = AdapterStage(AdapterSettings(GEOMETRY)).step(objects, 1.0).outputs[0]
    assert everyone.neighbourhoods.target_id.tolist() == [1, 3, 4]


def test_behind_a_resampler_two_messages_in_a_frame_are_not_noted():
    """20 Hz is the normal case for a resampled stage: the gate notes nothing; without, it does."""
    from lc_predictor.road.resampling import GridResampler
    stage = AdapterStage(AdapterSettings(GEOMETRY), resampler=GridResampler())
    noted = 0
    for k in range(40):
        noted += stage.step(_scene(k // 2), 10.0 + 0.05 * k + 0.001).events.noted[
            time_gate.SAME_FRAME]
    assert noted == 0 and not stage.gate.note_same_frame
    stage.resampler = None
    assert stage.gate.note_same_frame


def test_20_hz_stamps_are_processed_or_counted(model):
    pipeline = _pipeline(model)
    answered, same_frame = 0, 0
    for k in range(40):
        result = pipeline.step(_scene(k // 2), 10.0 + 0.05 * k + 0.001)
        answered += len(result.outputs)
        same_frame += result.events.noted[time_gate.SAME_FRAME]
        assert not result.events.dropped
    assert answered == 40  # every message answered
    assert same_frame >= 15  # and the ones that share a 0.1 s frame said so


def test_separate_stages_paired_by_stamp_equal_the_fused_pipeline(model):
    fused = _pipeline(model)
    adapter = AdapterStage(AdapterSettings(GEOMETRY))
    estimator = EstimatorStage(FAST)
    predictor = PredictorStage(model, PredictorSettings(min_history_steps=1,
                                                        max_pending_frames=3))
    for k in range(25):
        t = 5.0 + 0.1 * k
        want = fused.step(_scene(k), t).outputs[0].predictor
        nbh = adapter.step(_scene(k), t).outputs[0].neighbourhoods
        chars = estimator.step(nbh, t).outputs[0]
        if k == 10:  # this frame's characteristics never come
            assert predictor.receive_neighbourhoods(nbh, t).outputs == []
            continue
        values = from_message_values(chars.message_values())  # as the node receives them
        first = predictor.receive_characteristics(chars.vehicle_ids, values, t)
        assert first.outputs == []
        result = predictor.receive_neighbourhoods(nbh, t)
        (got,) = result.outputs
        if k < 10:
            np.testing.assert_allclose(got.probabilities, want.probabilities, atol=1e-12)
            assert got.history_length.tolist() == want.history_length.tolist()
        assert got.characteristics_valid.all()
        if k == 11:  # once a newer frame is complete, the incomplete one is counted
            assert result.events.dropped == {NO_CHARACTERISTICS: 1}


def test_training_windows_and_served_histories_follow_one_rule():
    rng = np.random.default_rng(3)
    frames = np.array([0, 1, 2, 3, 5, 6, 7, 8, 9, 10, 11, 13, 14, 20, 21, 22])  # with gaps
    vehicle = np.repeat([7, 8], frames.size)
    frame = np.concatenate([frames, frames + 2])
    features = rng.normal(size=(frame.size, 2)).astype(np.float32)
    rows, length = padded_windows(vehicle, frame, steps=4, min_steps=1)
    history = FeatureHistory(2, steps=4)
    served = {}
    for f in np.unique(frame):
        here = np.flatnonzero(frame == f)
        history.push(int(f), vehicle[here], features[here])
        windows, lengths = history.windows(vehicle[here])
        for i, w, n in zip(here, windows, lengths):
            served[int(i)] = (w[-n:], int(n))
    assert len(rows) == frame.size
    for window, n in zip(rows, length):
        got, got_n = served[int(window[-1])]
        assert got_n == n
        np.testing.assert_array_equal(got, features[window[-n:]])


def test_training_characteristics_come_from_the_estimator_stage_as_served():
    traj_rows = [(_scene(k), 20.0 + 0.1 * k) for k in range(35)]
    adapter = AdapterStage(AdapterSettings(GEOMETRY))
    parts = [adapter.step(objects, t).outputs[0].neighbourhoods for objects, t in traj_rows]
    table = Neighbourhoods(**{f.name: np.concatenate([getattr(p, f.name) for p in parts])
                              for f in fields(Neighbourhoods)})
    shuffled = np.random.default_rng(0).permutation(len(table))
    trained = estimate_table(table.select(shuffled), FAST)
    served = EstimatorStage(FAST)
    got = []
    for nbh, (_, t) in zip(parts, traj_rows):
        got.append(as_arrays(served.step(nbh, t).outputs[0].characteristics))
    for name, column in as_arrays(trained).items():
        np.testing.assert_array_equal(column[np.argsort(shuffled)],
                                      np.concatenate([g[name] for g in got]), err_msg=name)
    assert trained.window_length.max() > 20


def test_adapter_plug_ins_filter_then_resample_and_the_pipeline_follows(model):
    seen = []

    def slow_down(objects, time_s):
        seen.append(time_s)
        objects.v = objects.v * 0.5
        return objects

    def two_frames(objects, time_s):  # a stand-in resampler: this frame and the next
        return [(objects, time_s), (objects, time_s + 0.1)]

    adapter = AdapterSettings(GEOMETRY)
    pipeline = PipelineStage(model, adapter, FAST, PredictorSettings(min_history_steps=1))
    pipeline.adapter.filters = (slow_down,)
    pipeline.adapter.resampler = two_frames
    outputs = []
    for k in range(3):
        outputs += pipeline.step(_scene(k), 1.0 + 0.2 * k).outputs
    assert seen == [1.0, 1.2, 1.4]
    assert [round(out.time_s, 1) for out in outputs] == [1.0, 1.1, 1.2, 1.3, 1.4, 1.5]
    assert outputs[-1].predictor.history_length.tolist() == [6] * 4  # consecutive grid frames
    assert np.all(outputs[0].adapter.neighbourhoods.v[:, 0] == 10.0)


def test_a_p_d_model_predicts_from_neighbourhoods_alone(tmp_path):
    """P_D (no characteristics) loads, refuses P_C inputs, and the stage feeds it P_D rows."""
    from conftest import write_tiny_checkpoint
    from lc_predictor.model.checkpoint import ModelError
    from lc_predictor.model.features import layout_features, Normalisation, row_features
    names = layout_features('P_D')
    rng = np.random.default_rng(1)
    norm = Normalisation(rng.normal(size=len(names)).astype(np.float32),
                         rng.uniform(0.5, 2.0, len(names)).astype(np.float32))
    path = write_tiny_checkpoint(tmp_path / 'p_d.pt', 'P_D', norm)
    with pytest.raises(ModelError, match='P_D'):
        Predictor.from_checkpoint(path, layout_features('P_C'))
    model = Predictor.from_checkpoint(path, names)
    stage = PredictorStage(model, PredictorSettings(min_history_steps=1))
    assert not stage.needs_characteristics
    adapter = AdapterStage(AdapterSettings(GEOMETRY))
    rows = []
    for k in range(12):
        t = 5.0 + 0.1 * k
        nbh = adapter.step(_scene(k), t).outputs[0].neighbourhoods
        rows.append(row_features(nbh, None, names))
        assert stage.receive_characteristics(nbh.target_id, {}, t).outputs == []  # not waited for
        (got,) = stage.receive_neighbourhoods(nbh, t).outputs
    history = np.stack(rows, axis=1)  # (vehicles, 12 steps, 23), raw: predict normalises
    assert got.history_length.tolist() == [12] * 4
    np.testing.assert_allclose(got.probabilities, model.predict(history), atol=1e-5)
    assert not got.characteristics_valid.any()
