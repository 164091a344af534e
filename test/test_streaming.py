"""The window rule and its streaming form: the node's states equal the training windows."""

from lc_predictor.model.checkpoint import LoadedModel
from lc_predictor.model.dataset import padded_windows, WINDOW_RESTART_STEPS
from lc_predictor.model.features import Normalisation
from lc_predictor.model.inference import Predictor
from lc_predictor.model.lstm import LaneChangeLSTM, set_deterministic
from lc_predictor.model.online import FeatureHistory, window_capacity, window_length
from lc_predictor.model.streaming import WindowStreams
import numpy as np
import pytest
import torch

N_FEATURES = 6


def _predictor(restart_steps: int, seed: int = 0) -> Predictor:
    """Return a small torch model with a TTLC head and a long memory (forget gate near 1)."""
    set_deterministic(seed)
    model = LaneChangeLSTM(N_FEATURES, hidden_size=20, ttlc_bins=4).eval()
    with torch.no_grad():  # a long memory makes a window that starts wrongly visible
        model.lstm.bias_hh_l0[20:40] = 3.0
    rng = np.random.default_rng(seed)
    norm = Normalisation(rng.normal(size=N_FEATURES).astype(np.float32),
                         rng.uniform(0.5, 2.0, N_FEATURES).astype(np.float32))
    names = tuple(f'f{i}' for i in range(N_FEATURES))
    return Predictor(LoadedModel(model, norm, names, 'test', 3.0, 30, {}, {},
                                 (0.0, 1.0, 2.0, 3.0, 4.0), restart_steps=restart_steps))


def test_window_rule_grows_from_30_and_restarts():
    run = np.arange(0, 61)
    length = window_length(run, 30, 10)
    assert length[:30].tolist() == list(range(30))
    assert length[30:40].tolist() == list(range(30, 40))
    assert length[40:50].tolist() == list(range(30, 40)) and length[60] == 30
    assert window_length(run, 30, 1)[30:].tolist() == [30] * 31  # the paper's sliding window
    assert window_capacity(30, 10) == 39 and window_capacity(30, 1) == 30
    # every window starts at a history row 1 + k * restart_steps
    assert np.all((run - length) % 10 == 0)
    with pytest.raises(ValueError):
        window_length(run, 30, 0)


def test_training_windows_follow_the_rule():
    vehicle = np.r_[np.full(70, 7), np.full(20, 8)]
    frame = np.r_[np.arange(70), np.arange(20)]
    rows, length = padded_windows(vehicle, frame, steps=30, min_steps=10, restart_steps=10)
    assert rows.shape[1] == 39
    own = length[:61]  # vehicle 7, end frames 9..69
    assert own.tolist() == window_length(np.arange(10, 71), 30, 10).tolist()
    # the last row is the end row, the window's first real row is ``length`` back
    end = 69
    assert rows[60, -1] == end and rows[60, -length[60]] == end - length[60] + 1
    assert np.all(rows[60, :-length[60]] == rows[60, -length[60]])  # padding repeats it


@pytest.mark.parametrize('restart_steps', [1, WINDOW_RESTART_STEPS, 7])
@pytest.mark.parametrize('backend', ['torch', 'numpy'])
@pytest.mark.parametrize('finish', [False, True])
def test_streams_equal_the_batch_windows_through_gaps_and_duplicates(restart_steps, backend,
                                                                     finish):
    predictor = _predictor(restart_steps)
    if backend == 'numpy':
        predictor = Predictor(LoadedModel(predictor.numpy_model(), *[
            getattr(predictor.loaded, k) for k in (
                'normalisation', 'feature_names', 'layout', 'horizon_s', 'steps', 'training',
                'metrics', 'ttlc_edges', 'restart_steps')]))
    streams = WindowStreams(predictor)
    history = FeatureHistory(N_FEATURES, 30, restart_steps=restart_steps)
    rng = np.random.default_rng(restart_steps)
    worst, longest = 0.0, 0
    for frame in [*range(0, 95), *range(97, 140)]:  # a gap of two frames restarts histories
        ids = np.array([1, 2, 3, 2]) if frame % 11 == 4 else \
            np.array([1, 3]) if frame % 37 == 5 else np.array([1, 2, 3])
        rows = rng.normal(3.0, 2.0, (len(ids), N_FEATURES)).astype(np.float32)
        streams.push(frame, ids, predictor.normalise(rows))
        history.push(frame, ids, rows)
        present = np.unique(ids)
        hidden, length = streams.hidden(present)
        windows, batch_length = history.windows(present)
        np.testing.assert_array_equal(length, batch_length)
        streamed = predictor.outputs(*streams.model.heads(hidden))
        batch = predictor.predict_with_ttlc(windows, batch_length)
        worst = max(worst, *(float(np.abs(a - b).max()) for a, b in zip(streamed, batch)))
        longest = max(longest, int(length.max()))
        if finish:  # as a node does after publishing; else the next push does it
            streams.finish()
    assert worst < 1e-5
    assert longest == window_capacity(30, restart_steps)
    assert history.restarts > 0 and len(streams) == 3
    assert streams.drop_stale(200, 10) == [1, 2, 3] and len(streams) == 0


def test_push_steps_only_the_read_windows_and_finish_the_rest():
    """The prediction's window is stepped before the output, the K - 1 younger ones after."""
    predictor = _predictor(WINDOW_RESTART_STEPS)
    streams = WindowStreams(predictor)
    stepped = []
    advance = streams.model.advance
    streams.model.advance = lambda x, h, c: (stepped.append(len(x)), advance(x, h, c))
    rows = np.zeros((5, N_FEATURES), np.float32)
    for frame in range(3):
        stepped.clear()
        streams.push(frame, np.arange(5), rows)
        assert stepped == [5]
        streams.predict(np.arange(5))
        stepped.clear()
        streams.finish()
        assert stepped == [5 * (streams.states - 1)] and streams.states == 4
        streams.finish()  # nothing left
        assert stepped == [5 * (streams.states - 1)]
        streams.push(frame, np.arange(5), rows)  # same frame again: nothing to step
        assert stepped == [5 * (streams.states - 1)]
    streams.push(3, np.arange(5), rows)
    stepped.clear()
    streams.push(4, np.arange(5), rows)  # no finish since the last push: done first
    assert stepped == [5 * (streams.states - 1), 5]


def test_a_wrong_start_would_show():
    """The comparison above can fail: a stream that never restarts its windows differs."""
    predictor = _predictor(10)
    streams = WindowStreams(predictor)
    history = FeatureHistory(N_FEATURES, 30, restart_steps=10)
    rng = np.random.default_rng(0)
    h = c = np.zeros((1, 20), np.float32)
    model = streams.model
    for frame in range(45):
        rows = rng.normal(size=(1, N_FEATURES)).astype(np.float32)
        streams.push(frame, np.array([4]), predictor.normalise(rows))
        history.push(frame, np.array([4]), rows)
        h, c = h.copy(), c.copy()
        model.advance(predictor.normalise(rows), h, c)  # one state from the first row on
    hidden, length = streams.hidden(np.array([4]))
    assert length[0] == 35
    assert np.abs(hidden - h).max() > 1e-3
    windows, batch_length = history.windows(np.array([4]))
    np.testing.assert_allclose(predictor.outputs(*model.heads(hidden))[0],
                               predictor.predict(windows, batch_length), atol=1e-6)
