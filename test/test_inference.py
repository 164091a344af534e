"""Batch inference: the fast paths give the numbers of the plain packed LSTM pass."""

from __future__ import annotations

from lc_predictor.model.checkpoint import LoadedModel
from lc_predictor.model.features import Normalisation
from lc_predictor.model.inference import Predictor
from lc_predictor.model.lstm import LaneChangeLSTM, set_deterministic
import numpy as np
import pytest
import torch

FEATURES = 5


@pytest.fixture(scope='module')
def predictor() -> Predictor:
    """Return an untrained model with a TTLC head and a non-trivial normalisation."""
    set_deterministic(0)
    names = tuple(f'f{i}' for i in range(FEATURES))
    model = LaneChangeLSTM(FEATURES, hidden_size=12, ttlc_bins=4).eval()
    norm = Normalisation(np.linspace(-1, 1, FEATURES).astype(np.float32),
                         np.linspace(0.5, 2, FEATURES).astype(np.float32))
    return Predictor(LoadedModel(model, norm, names, 'test', 3.0, 30, {}, {},
                                 ttlc_edges=(0.0, 0.5, 1.0, 2.0, 3.0)))


def _reference(predictor: Predictor, windows: np.ndarray, lengths: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
    """Return class and TTLC softmax of one packed pass over all windows (the plain way)."""
    x = torch.from_numpy(predictor.loaded.normalisation.apply(windows))
    with torch.no_grad():
        logits, ttlc = predictor.model.forward_heads(x, torch.as_tensor(lengths))
    return (torch.softmax(logits.double(), 1).numpy(), torch.softmax(ttlc.double(), 1).numpy())


def _windows(n: int, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    windows = rng.normal(size=(n, 30, FEATURES)).astype(np.float32)
    windows[rng.random(windows.shape) < 0.05] = np.nan  # invalid characteristics
    lengths = np.where(rng.random(n) < 0.5, 30, rng.integers(1, 30, n))
    return windows, lengths


def test_mixed_full_and_short_histories_match_one_packed_pass(predictor):
    windows, lengths = _windows(40)
    expected, _ = _reference(predictor, windows, lengths)
    got = predictor.predict(windows, lengths)
    np.testing.assert_allclose(got, expected, atol=1e-6)
    assert not np.allclose(got, got[::-1])  # rows differ: the order check below means something
    order = np.random.default_rng(2).permutation(40)
    np.testing.assert_allclose(predictor.predict(windows[order], lengths[order]), got[order],
                               atol=1e-6)
    for only in (lengths == 30, lengths < 30):  # all full (plain pass) or all packed
        np.testing.assert_allclose(predictor.predict(windows[only], lengths[only]),
                                   expected[only], atol=1e-6)
    np.testing.assert_allclose(predictor.predict(windows[lengths == 30]),
                               expected[lengths == 30], atol=1e-6)


def test_normalised_rows_give_the_same_prediction(predictor):
    windows, lengths = _windows(10, seed=3)
    np.testing.assert_array_equal(
        predictor.predict_normalised(predictor.normalise(windows), lengths),
        predictor.predict(windows, lengths))


def test_ttlc_comes_from_the_same_single_pass(predictor):
    from lc_predictor.model.ttlc import expected_time
    windows, lengths = _windows(20, seed=4)
    p, mean, spread = predictor.predict_with_ttlc(windows, lengths)
    expected_p, bins = _reference(predictor, windows, lengths)
    np.testing.assert_allclose(p, expected_p, atol=1e-6)
    expected_mean, expected_spread = expected_time(bins, np.array(predictor.loaded.ttlc_edges))
    np.testing.assert_allclose(mean, expected_mean, atol=1e-5)
    np.testing.assert_allclose(spread, expected_spread, atol=1e-5)
    empty = predictor.predict_with_ttlc(np.zeros((0, 30, FEATURES)), np.zeros(0, np.int64))
    assert [a.shape[0] for a in empty] == [0, 0, 0]


def test_bad_lengths_are_clear_errors(predictor):
    windows, lengths = _windows(4)
    with pytest.raises(ValueError, match='3 history lengths for 4 windows'):
        predictor.predict(windows, lengths[:3])
    with pytest.raises(ValueError, match='within 1..T'):
        predictor.predict(windows, np.array([30, 0, 5, 5]))
    assert predictor.predict(windows[:0], lengths[:0]).shape == (0, 3)
