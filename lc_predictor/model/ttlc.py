"""
Time to lane change (TTLC): 0.5 s bins, their targets, expected value, spread and error.

The LSTM's second head gives logits over the bins ``[0, 0.5), [0.5, 1.0), ... [H - 0.5, H]``
of the time until the target vehicle's reference point crosses the marking (the label's
``time_to_lane_change``, 0 < t <= H). A distribution rather than one number: a change seen
early is genuinely uncertain in time, and the spread says how much. The expected time is the
probability-weighted mean of the bin centres, the spread its standard deviation. The head is
trained only on windows with a true change (LCL/LCR label); on lane-keeping windows its output
means "if a change happens within H, when".
"""

from __future__ import annotations

from lc_predictor.maneuvers import LANE_KEEP
import numpy as np

TTLC_BIN_S = 0.5


def bin_edges(horizon_s: float, width_s: float = TTLC_BIN_S) -> np.ndarray:
    """
    Return the bin edges ``0, width, ..., horizon`` (s).

    :param horizon_s: label horizon H (a multiple of ``width_s``).
    :param width_s: bin width.
    :return: float64 (n_bins + 1,) edges.
    """
    n_bins = int(round(float(horizon_s) / float(width_s)))
    if n_bins < 1 or abs(n_bins * width_s - horizon_s) > 1e-6:
        raise ValueError(f'horizon {horizon_s} s is not a positive multiple of {width_s} s')
    return np.arange(n_bins + 1, dtype=np.float64) * float(width_s)


def bin_targets(time_to_lane_change: np.ndarray, label: np.ndarray,
                edges: np.ndarray) -> np.ndarray:
    """
    Return the TTLC bin of each window with a true change, -1 for the others.

    :param time_to_lane_change: (N,) seconds to the change, < 0 where none follows.
    :param label: (N,) class of each window (LK windows get -1).
    :param edges: bin edges from :func:`bin_edges`.
    :return: int64 (N,) bin index in 0..n_bins - 1 or -1.
    """
    t = np.asarray(time_to_lane_change, dtype=np.float64)
    n_bins = len(edges) - 1
    index = np.clip(np.searchsorted(edges, t, side='right') - 1, 0, n_bins - 1)
    valid = (t >= 0) & (np.asarray(label) != LANE_KEEP) & np.isfinite(t)
    return np.where(valid, index, -1).astype(np.int64)


def expected_time(probabilities: np.ndarray, edges: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
    """
    Return the expected TTLC and its standard deviation from bin probabilities.

    :param probabilities: (N, n_bins) rows summing to 1.
    :param edges: bin edges (s).
    :return: expected time (N,) and spread (N,), s.
    """
    p = np.asarray(probabilities, dtype=np.float64)
    centres = (np.asarray(edges[:-1]) + np.asarray(edges[1:])) / 2.0
    mean = p @ centres
    var = np.maximum(p @ centres ** 2 - mean ** 2, 0.0)
    return mean, np.sqrt(var)


def ttlc_errors(predicted_s: np.ndarray, time_to_lane_change: np.ndarray, label: np.ndarray,
                spread_s: np.ndarray | None = None) -> dict:
    """
    Return RMSE, MAE and bias of the predicted TTLC on windows with a true change.

    :param predicted_s: (N,) predicted time to the change (s).
    :param time_to_lane_change: (N,) true time, < 0 where none follows.
    :param label: (N,) class of each window (LK windows are left out).
    :param spread_s: (N,) predicted spread; gives the share of true times within +- 1 spread.
    :return: ``count``, ``rmse``, ``mae``, ``bias`` (s; NaN without changes) and, with a
        spread, ``within_1sd``; also per 1 s bin of the true time.
    """
    t = np.asarray(time_to_lane_change, dtype=np.float64)
    mask = (t >= 0) & (np.asarray(label) != LANE_KEEP)
    err = np.asarray(predicted_s, dtype=np.float64)[mask] - t[mask]

    def summary(e: np.ndarray) -> dict:
        if e.size == 0:
            return {'count': 0, 'rmse': float('nan'), 'mae': float('nan'),
                    'bias': float('nan')}
        return {'count': int(e.size), 'rmse': float(np.sqrt(np.mean(e ** 2))),
                'mae': float(np.mean(np.abs(e))), 'bias': float(np.mean(e))}

    out = summary(err)
    if spread_s is not None and err.size:
        out['within_1sd'] = float(np.mean(np.abs(err) <= np.asarray(spread_s)[mask]))
    out['by_true_time'] = []
    for low in range(int(np.ceil(t[mask].max())) if err.size else 0):
        in_bin = (t[mask] > low) & (t[mask] <= low + 1)
        out['by_true_time'].append(dict(summary(err[in_bin]), low=low, high=low + 1))
    return out
