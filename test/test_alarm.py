"""The causal alarm decision: hysteresis, per-track state, settings, stage == offline."""

import json

from lc_predictor.maneuvers import LANE_CHANGE_LEFT, LANE_CHANGE_RIGHT, LANE_KEEP
from lc_predictor.model import metrics
from lc_predictor.model.alarm import (alarm_settings_path, AlarmSettings, AlarmSettingsError,
                                      AlarmTracker, decide, load_alarm_settings,
                                      save_alarm_settings)
from lc_predictor.model.inference import Predictor
from lc_predictor.stages import AdapterSettings, AdapterStage, PredictorSettings, PredictorStage
from lc_predictor.traffic.tracked_objects import LaneGeometry, ObjectFrame
import numpy as np
import pytest

HYSTERESIS = AlarmSettings(on_threshold=0.5, off_threshold=0.3)


def _p(change: float, side: int = LANE_CHANGE_LEFT) -> np.ndarray:
    """Return [LCL, LCR, LK] with P(change) = ``change`` on one side."""
    row = np.zeros(3)
    row[side], row[LANE_KEEP] = change, 1.0 - change
    return row


def _run(tracker: AlarmTracker, frames, vid: int = 7) -> list[int]:
    """Feed one track frame by frame; return its manoeuvres."""
    return [int(tracker.update(f, [vid], _p(c)[None])[0]) for f, c in frames]


FLICKER = [0.2, 0.55, 0.45, 0.6, 0.42, 0.58, 0.48, 0.52, 0.1, 0.1]  # around 0.5, then calm


def test_flicker_around_the_threshold_is_one_onset_not_four():
    frames = list(enumerate(FLICKER))
    decided = _run(AlarmTracker(HYSTERESIS), frames)
    assert decided == [LANE_KEEP] + [LANE_CHANGE_LEFT] * 7 + [LANE_KEEP] * 2
    argmax = [int(_p(c).argmax()) for c in FLICKER]
    n = len(FLICKER)
    vid, frame, truth = np.zeros(n), np.arange(n), np.full(n, LANE_KEEP)
    onsets = [metrics.false_alarm_rate(vid, frame, truth, np.array(d), stride_frames=1,
                                       frame_period_s=0.1)['alarms'] for d in (decided, argmax)]
    assert onsets == [1, 4]


def test_smoothing_and_confirmation_suppress_a_one_frame_spike():
    spike = [0.1, 0.1, 0.9, 0.1, 0.1]
    plain = _run(AlarmTracker(AlarmSettings(0.5, 0.5)), enumerate(spike))
    assert plain.count(LANE_CHANGE_LEFT) == 1
    for settings in (AlarmSettings(0.5, 0.5, smoothing_s=0.3),
                     AlarmSettings(0.5, 0.5, confirm_frames=2)):
        assert _run(AlarmTracker(settings), enumerate(spike)) == [LANE_KEEP] * 5
    held = [0.1, 0.9, 0.9, 0.9]  # a sustained rise still gets through, one frame later
    assert _run(AlarmTracker(AlarmSettings(0.5, 0.5, confirm_frames=2)), enumerate(held)) == \
        [LANE_KEEP, LANE_KEEP, LANE_CHANGE_LEFT, LANE_CHANGE_LEFT]


def test_direction_is_the_larger_side_and_state_is_per_track():
    tracker = AlarmTracker(HYSTERESIS)
    p = np.array([_p(0.8, LANE_CHANGE_RIGHT), _p(0.1), [0.3, 0.35, 0.35]])
    assert tracker.update(0, [1, 2, 3], p).tolist() == [LANE_CHANGE_RIGHT, LANE_KEEP,
                                                        LANE_CHANGE_RIGHT]
    # next frame, other order: track 1 stays on at 0.4 (above off), track 2 at 0.4 stays off
    p = np.array([_p(0.4), _p(0.4, LANE_CHANGE_RIGHT)])
    assert tracker.update(1, [2, 1], p).tolist() == [LANE_KEEP, LANE_CHANGE_RIGHT]
    assert len(tracker) == 3


def test_a_gap_or_a_dropped_track_starts_afresh():
    tracker = AlarmTracker(HYSTERESIS)
    assert _run(tracker, [(0, 0.8), (1, 0.4)]) == [LANE_CHANGE_LEFT] * 2  # held by hysteresis
    assert _run(tracker, [(3, 0.4)]) == [LANE_KEEP]  # frame 2 missing: fresh, 0.4 < on
    assert _run(tracker, [(4, 0.8)]) == [LANE_CHANGE_LEFT]
    tracker.drop_stale(10, 5)
    assert len(tracker) == 0
    assert _run(tracker, [(5, 0.4)]) == [LANE_KEEP]  # dropped: fresh again
    p = np.array([_p(0.8), _p(0.4), _p(0.4), _p(0.4)])
    assert decide([7, 7, 7, 7], [0, 1, 3, 4], p, HYSTERESIS).tolist() == \
        [LANE_CHANGE_LEFT, LANE_CHANGE_LEFT, LANE_KEEP, LANE_KEEP]  # the same rule offline


def test_offline_decision_equals_the_tracker_on_shuffled_rows():
    rng = np.random.default_rng(1)
    settings = AlarmSettings(0.55, 0.35, smoothing_s=0.2, confirm_frames=2)
    vid = np.repeat([3, 9, 4], 40)
    frame = np.concatenate([np.arange(40), np.arange(5, 45), np.r_[0:20, 25:45]])  # a gap
    p = rng.dirichlet([1.0, 1.0, 2.0], len(vid))
    tracker = AlarmTracker(settings)
    online = np.zeros(len(vid), dtype=int)
    for f in np.unique(frame):
        rows = np.flatnonzero(frame == f)
        online[rows] = tracker.update(int(f), vid[rows], p[rows])
    order = rng.permutation(len(vid))
    offline = np.empty(len(vid), dtype=int)
    offline[order] = decide(vid[order], frame[order], p[order], settings)
    assert offline.tolist() == online.tolist()
    assert len(set(online.tolist())) == 3  # all three manoeuvres occur: a real comparison
    assert decide(vid, frame, p, None).tolist() == p.argmax(axis=1).tolist()


@pytest.mark.parametrize('values', [
    {'on_threshold': 0.4, 'off_threshold': 0.5}, {'on_threshold': 1.2},
    {'off_threshold': 0.0}, {'smoothing_s': -0.1}, {'on_threshold': float('nan')},
    {'confirm_frames': 0}, {'confirm_frames': 1.5}, {'confirm_frames': True},
    {'smoothing_s': 'fast'}, {'threshold': 0.5}])
def test_invalid_settings_are_refused(values):
    with pytest.raises(AlarmSettingsError):
        AlarmSettings.from_dict(values)


def test_settings_beside_the_model_roundtrip_and_are_tied_to_it(tmp_path):
    model = tmp_path / 'm.pt'
    model.write_bytes(b'weights')
    assert load_alarm_settings(model)[0] is None
    settings = AlarmSettings(0.9, 0.8, smoothing_s=0.2, confirm_frames=3)
    path = save_alarm_settings(model, settings, {'tuned_on': 'dev'})
    assert path == alarm_settings_path(model) == tmp_path / 'm.alarm.json'
    assert load_alarm_settings(model)[0] == settings
    model.write_bytes(b'retrained')  # another model: its thresholds mean nothing here
    loaded, why = load_alarm_settings(model)
    assert loaded is None and 'another model' in why
    path.write_text(json.dumps({'settings': {'on_threshold': 0.2, 'off_threshold': 0.3}}))
    with pytest.raises(AlarmSettingsError, match='off_threshold'):
        load_alarm_settings(model)
    path.write_text('{')
    with pytest.raises(AlarmSettingsError):
        load_alarm_settings(model)


class _Scripted(Predictor):
    """The tiny model's shape with scripted, flickering probabilities (a seeded stream)."""

    def __init__(self, inner: Predictor) -> None:
        self.__dict__.update(inner.__dict__)
        self._rng = np.random.default_rng(5)

    @property
    def has_ttlc(self) -> bool:
        return False

    def outputs(self, logits, ttlc_logits):
        return self._rng.dirichlet([1.0, 1.0, 1.5], len(logits)), None, None


def _frame(k: int) -> ObjectFrame:
    ids = np.array([1, 2, 3]) if k < 12 or k > 15 else np.array([1, 3])  # 2 leaves, returns
    n = len(ids)
    lane = np.arange(n) + 1
    return ObjectFrame(ids=ids, is_host=np.zeros(n, bool), s=100.0 + 2.0 * k + 30.0 * ids,
                       d=(lane - 0.5) * 3.66, v=np.full(n, 20.0), vd=np.zeros(n),
                       has_vd=np.ones(n, bool), a=np.zeros(n), has_a=np.ones(n, bool),
                       length=np.full(n, 4.5), width=np.full(n, 1.8), lane=lane)


def test_stage_publishes_the_decision_the_offline_path_scores(tiny_model_path):
    settings = AlarmSettings(0.6, 0.4, smoothing_s=0.1)
    stage = PredictorStage(_Scripted(Predictor.from_checkpoint(tiny_model_path)),
                           PredictorSettings(min_history_steps=3, alarm=settings))
    adapter = AdapterStage(AdapterSettings(LaneGeometry(lane_count=3, ramp_lanes=0)))
    rows = []
    for k in range(30):
        nbh = adapter.step(_frame(k), 10.0 + 0.1 * k).outputs[0].neighbourhoods
        for out in stage.step(nbh, None, 10.0 + 0.1 * k).outputs:
            assert out.target_lane.shape == out.decided.shape
            rows += [(v, out.frame, *p, m) for v, p, m in
                     zip(out.vehicle_ids, out.probabilities, out.maneuver)]
    table = np.array(rows)
    vid, frame, p, published = table[:, 0], table[:, 1], table[:, 2:5], table[:, 5]
    assert len(np.unique(vid)) == 3 and len(table) > 60
    assert decide(vid, frame, p, settings).tolist() == published.tolist()
    assert published.tolist() != p.argmax(axis=1).tolist()  # the decision is not the argmax


def test_message_carries_the_decided_maneuver():
    from lc_predictor.nodes.conversions import predictions_to_msg
    from std_msgs.msg import Header
    p = np.array([[0.3, 0.2, 0.5], [0.1, 0.2, 0.7], [np.nan, 0.0, 0.0]])
    msg = predictions_to_msg([1, 2, 3], p, [30, 30, 30], [True] * 3, Header(),
                             maneuver=np.array([LANE_CHANGE_LEFT, LANE_KEEP, LANE_KEEP]))
    assert [m.maneuver for m in msg.predictions] == [LANE_CHANGE_LEFT, LANE_KEEP,
                                                     LANE_CHANGE_LEFT]  # row 3: uniform
    plain = predictions_to_msg([1, 2], p[:2], [30, 30], [True] * 2, Header())
    assert [m.maneuver for m in plain.predictions] == [LANE_KEEP, LANE_KEEP]


def test_evaluate_scores_the_models_alarm_decision(tmp_path, tiny_model_path):
    import shutil

    from lc_predictor.evaluation_cli import evaluate_data
    from pathlib import Path
    bag = Path(__file__).resolve().parents[1] / 'bags' / 'sumo_i80_demo'
    model = tmp_path / 'm.pt'
    for suffix in ('.pt', '.npz'):
        if tiny_model_path.with_suffix(suffix).exists():
            shutil.copy(tiny_model_path.with_suffix(suffix), model.with_suffix(suffix))
    plain = evaluate_data(bag, tmp_path / 'a', model_path=model, bootstrap=0)
    assert plain['decision'].startswith('argmax') and plain['alarm'] is None
    settings = AlarmSettings(0.99, 0.99)  # the untrained model's P(change) is about 2/3: never
    save_alarm_settings(model, settings)
    alarmed = evaluate_data(bag, tmp_path / 'b', model_path=model, bootstrap=0, use_alarm=True)
    assert alarmed['alarm'] == settings.to_dict()
    base, tuned = plain['predictors']['model'], alarmed['predictors']['model']
    assert base['false_alarms']['onsets'] > 0 == tuned['false_alarms']['onsets']
    assert np.array(tuned['confusion'])[:, :2].sum() == 0  # every row decided LK
    forced = evaluate_data(bag, tmp_path / 'c', model_path=model, bootstrap=0, use_alarm=False)
    assert forced['predictors']['model']['confusion'] == base['confusion']


def test_training_tool_writes_dev_predictions_the_tuning_tool_reads(tmp_path):
    import importlib.util
    from pathlib import Path

    from lc_predictor.model.dataset import WindowDataset
    tools = Path(__file__).resolve().parents[1] / 'tools'
    loaded = {}
    for name in ('train_shipped_model', 'tune_alarm'):
        spec = importlib.util.spec_from_file_location(name, tools / f'{name}.py')
        loaded[name] = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(loaded[name])
    label = np.array([LANE_KEEP] * 40 + [LANE_CHANGE_RIGHT] * 20)
    n = len(label)
    ttc = np.r_[np.full(40, -1.0), np.arange(20, 0, -1) * 0.1]
    dev = WindowDataset(
        features=np.zeros((n, 1), np.float32), feature_names=('x',),
        window_rows=np.arange(n)[:, None], label=label, time_to_lane_change=ttc,
        vehicle_id=np.repeat([1, 2, 3], 20), end_frame=np.tile(np.arange(20), 3),
        row_lateral_offset=np.zeros(n), row_vd=np.zeros(n),
        row_left_lane_exists=np.ones(n, bool), row_right_lane_exists=np.ones(n, bool))
    p = np.tile([0.1, 0.2, 0.7], (n, 1))
    p[50:] = [0.02, 0.9, 0.08]  # vehicle 3 is called in its last second only
    path = tmp_path / 'dev_predictions.npz'
    loaded['train_shipped_model'].save_dev_predictions(path, dev, {'P_C tuned': (p, None, None)},
                                                       'P_C tuned')
    assert loaded['tune_alarm'].main(['--oof', str(path), '--out', str(tmp_path / 'r')]) == 0
    grid = json.loads((tmp_path / 'r' / 'grid.json').read_text())
    chosen = grid['results']['model (OOF)']['chosen']
    assert chosen['onsets'] == 0 and chosen['recall_0_1'] == 1.0 and chosen['recall_1_2'] == 0.0
    assert 'lateral rule' in grid['results']
