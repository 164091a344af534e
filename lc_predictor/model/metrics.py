"""
Classification metrics of lane-change predictions: scikit-learn plus what it lacks.

Confusion matrix, precision / recall / F1 (0 when undefined), ROC curve and AUC, the Brier score
and the calibration curve are scikit-learn's (:mod:`sklearn.metrics`,
:func:`sklearn.calibration.calibration_curve`); these wrappers fix the class labels, so a class
absent from a test set still gets its row, and return NaN instead of warning when a metric is
undefined. The multi-class Brier score is mean_i sum_c (p_ic - [y_i = c])^2 (0 perfect, 2 worst).
Written here because no library has them: the expected calibration error, percentile intervals of
a cluster bootstrap over vehicles (windows of one vehicle are strongly correlated, and lane-change
events are few), false alarms per vehicle-hour (alarm onsets: a window of true LK predicted
LCL/LCR whose previous window of the same vehicle was not an alarm) and recall / AUC by time to
the lane change.
"""

from __future__ import annotations

from typing import Callable
import warnings

from lc_predictor.maneuvers import LANE_KEEP, NUM_CLASSES
import numpy as np
from sklearn import metrics as skm
from sklearn.calibration import calibration_curve
from sklearn.exceptions import UndefinedMetricWarning

SECONDS_PER_HOUR = 3600.0


def confusion_matrix(y_true: np.ndarray, y_pred: np.ndarray,
                     n_classes: int = NUM_CLASSES) -> np.ndarray:
    """Return counts (n_classes, n_classes): row = true class, column = predicted class."""
    return skm.confusion_matrix(y_true, y_pred, labels=np.arange(n_classes))


def classification_scores(y_true: np.ndarray, y_pred: np.ndarray,
                          n_classes: int = NUM_CLASSES) -> dict:
    """
    Return accuracy, per-class precision / recall / F1 / support and macro-F1.

    :param y_true: (N,) true classes.
    :param y_pred: (N,) predicted classes.
    :param n_classes: number of classes.
    :return: a JSON-ready dict of floats and lists; scores of a class that is neither true nor
        predicted are 0, and macro-F1 averages over all ``n_classes``.
    """
    labels = np.arange(n_classes)
    precision, recall, f1, support = skm.precision_recall_fscore_support(
        y_true, y_pred, labels=labels, zero_division=0.0)
    cm = confusion_matrix(y_true, y_pred, n_classes)
    return {
        'accuracy': float(np.trace(cm) / max(cm.sum(), 1)),
        'precision': precision.tolist(),
        'recall': recall.tolist(),
        'f1': f1.tolist(),
        'support': support.tolist(),
        'macro_f1': float(f1.mean()),
        'confusion': cm.tolist(),
    }


def roc_curve(score: np.ndarray, positive: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Return the ROC curve (fpr, tpr, thresholds) of scores against binary truth.

    Thresholds are the distinct scores in decreasing order after a leading +inf; point k
    classifies ``score >= thresholds[k]`` as positive. A rate whose side is empty is NaN.
    """
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', UndefinedMetricWarning)
        return skm.roc_curve(np.asarray(positive, dtype=bool), np.asarray(score, dtype=np.float64),
                             drop_intermediate=False)


def auc(fpr: np.ndarray, tpr: np.ndarray) -> float:
    """Return the trapezoidal area under a curve given by monotonic x = fpr."""
    return float(skm.auc(fpr, tpr))


def roc_auc(score: np.ndarray, positive: np.ndarray) -> float:
    """Return the ROC AUC, ties counting one half (NaN when one side is empty)."""
    positive = np.asarray(positive, dtype=bool)
    if positive.all() or not positive.any():
        return float('nan')
    return float(skm.roc_auc_score(positive, np.asarray(score, dtype=np.float64)))


def _probabilities(probabilities: np.ndarray, tolerance: float = 1e-9) -> np.ndarray:
    """
    Return probabilities as float64 clipped into [0, 1] (scikit-learn refuses rounding errors).

    :raises ValueError: for values more than ``tolerance`` outside [0, 1] or not finite.
    """
    p = np.asarray(probabilities, dtype=np.float64)
    if not (np.isfinite(p).all() and (p >= -tolerance).all() and (p <= 1.0 + tolerance).all()):
        raise ValueError('probabilities must be finite and within [0, 1]')
    return np.clip(p, 0.0, 1.0)


def brier_score(probabilities: np.ndarray, y_true: np.ndarray) -> float:
    """
    Return the multi-class Brier score of (N, C) probabilities (0 perfect, 2 worst).

    :raises ValueError: for probabilities more than 1e-9 outside [0, 1] or not finite.
    """
    p = _probabilities(probabilities)
    return float(skm.brier_score_loss(np.asarray(y_true, dtype=np.int64), p,
                                      labels=np.arange(p.shape[1]), scale_by_half=False))


def reliability(probability: np.ndarray, positive: np.ndarray,
                bins: int = 10) -> dict:
    """
    Return the reliability diagram data of one class's probabilities.

    :param probability: (N,) predicted probability of the class; values a rounding error
        outside [0, 1] (such as ``1 - P(LK)``) are clipped into it.
    :param positive: (N,) whether the class is true.
    :param bins: equal-width probability bins on [0, 1], each (low, high] except the first,
        which also holds 0 (scikit-learn's binning).
    :return: per bin the mean predicted probability, the observed frequency (NaN when empty)
        and the count, plus the expected calibration error (count-weighted mean gap).
    :raises ValueError: for probabilities more than 1e-9 outside [0, 1] or not finite.
    """
    p = _probabilities(probability)
    y = np.asarray(positive, dtype=bool)
    which = np.searchsorted(np.linspace(0.0, 1.0, bins + 1)[1:-1], p)
    count = np.bincount(which, minlength=bins)
    used = count > 0
    mean_p = np.full(bins, np.nan)
    observed = np.full(bins, np.nan)
    if len(p):
        observed[used], mean_p[used] = calibration_curve(y, p, n_bins=bins, strategy='uniform')
    ece = float(np.sum(count[used] * np.abs(mean_p[used] - observed[used])) / max(len(p), 1))
    return {'mean_predicted': mean_p.tolist(), 'observed': observed.tolist(),
            'count': count.tolist(), 'ece': ece}


def bootstrap_interval(metric: Callable[[np.ndarray], float], cluster: np.ndarray, *,
                       n_resamples: int = 500, level: float = 0.95,
                       seed: int = 0) -> tuple[float, float]:
    """
    Return a percentile confidence interval of a metric by resampling clusters.

    :param metric: maps an index array of windows to the metric value.
    :param cluster: (N,) cluster (vehicle) of each window; whole clusters are resampled.
    :param n_resamples: bootstrap resamples.
    :param level: coverage of the interval.
    :param seed: random seed.
    :return: (low, high); NaN resamples are ignored.
    """
    cluster = np.asarray(cluster)
    ids, inverse = np.unique(cluster, return_inverse=True)
    members = [np.flatnonzero(inverse == k) for k in range(len(ids))]
    rng = np.random.default_rng(seed)
    values = []
    for _ in range(n_resamples):
        picked = rng.integers(0, len(ids), len(ids))
        values.append(metric(np.concatenate([members[k] for k in picked])))
    values = np.asarray(values, dtype=np.float64)
    values = values[np.isfinite(values)]
    if values.size == 0:
        return float('nan'), float('nan')
    tail = (1.0 - level) / 2.0 * 100.0
    low, high = np.percentile(values, [tail, 100.0 - tail])
    return float(low), float(high)


def false_alarm_rate(vehicle_id: np.ndarray, end_frame: np.ndarray, y_true: np.ndarray,
                     y_pred: np.ndarray, *, stride_frames: int,
                     frame_period_s: float) -> dict:
    """
    Return alarm onsets per vehicle-hour of lane keeping.

    :param vehicle_id: (N,) vehicle of each window.
    :param end_frame: (N,) last frame of each window.
    :param y_true: (N,) true classes.
    :param y_pred: (N,) predicted classes.
    :param stride_frames: frames between consecutive LK windows of a vehicle (the dataset's LK
        stride); each LK window stands for that many frames of lane keeping.
    :param frame_period_s: seconds per frame.
    :return: ``alarms``, ``lk_hours`` and ``per_hour`` (NaN without lane keeping).
    """
    lk = np.asarray(y_true) == LANE_KEEP
    vid = np.asarray(vehicle_id)[lk]
    frame = np.asarray(end_frame)[lk]
    alarm = np.asarray(y_pred)[lk] != LANE_KEEP
    order = np.lexsort((frame, vid))
    vid, frame, alarm = vid[order], frame[order], alarm[order]
    follows = np.zeros(len(vid), dtype=bool)
    follows[1:] = (vid[1:] == vid[:-1]) & (frame[1:] - frame[:-1] <= stride_frames)
    previous_alarm = np.zeros(len(vid), dtype=bool)
    previous_alarm[1:] = alarm[:-1]
    onsets = int(np.sum(alarm & ~(follows & previous_alarm)))
    hours = len(vid) * stride_frames * frame_period_s / SECONDS_PER_HOUR
    return {'alarms': onsets, 'lk_hours': hours,
            'per_hour': onsets / hours if hours > 0 else float('nan')}


def recall_by_time_to_lane_change(time_to_lane_change: np.ndarray, y_true: np.ndarray,
                                  y_pred: np.ndarray,
                                  edges: tuple[float, ...] = (0.0, 1.0, 2.0, 3.0)) -> list[dict]:
    """
    Return, per time-to-lane-change bin, the lane-change windows and their recall.

    :param time_to_lane_change: (N,) seconds to the change (-1 for LK).
    :param y_true: (N,) true classes.
    :param y_pred: (N,) predicted classes.
    :param edges: bin edges in seconds, bins are (low, high].
    :return: one dict per bin: ``low``, ``high``, ``count``, ``recall`` (NaN when empty).
    """
    ttlc = np.asarray(time_to_lane_change, dtype=np.float64)
    y_true = np.asarray(y_true)
    lc = y_true != LANE_KEEP
    out = []
    for low, high in zip(edges[:-1], edges[1:]):
        inside = lc & (ttlc > low) & (ttlc <= high)
        hits = np.sum(np.asarray(y_pred)[inside] == y_true[inside])
        out.append({'low': low, 'high': high, 'count': int(inside.sum()),
                    'recall': float(hits / inside.sum()) if inside.any() else float('nan')})
    return out


def auc_by_time_to_lane_change(p_change: np.ndarray, time_to_lane_change: np.ndarray,
                               y_true: np.ndarray,
                               edges: tuple[float, ...] = (0.0, 1.0, 2.0, 3.0)) -> list[dict]:
    """
    Return, per time-to-lane-change bin, the AUC of P(change) against all lane-keep windows.

    :param p_change: (N,) predicted probability of a change, ``1 - P(LK)``.
    :param time_to_lane_change: (N,) seconds to the change (-1 for LK).
    :param y_true: (N,) true classes.
    :param edges: bin edges in seconds, bins are (low, high].
    :return: one dict per bin: ``low``, ``high``, ``count`` (change windows), ``auc`` (NaN when
        either side is empty).
    """
    p = np.asarray(p_change, dtype=np.float64)
    ttlc = np.asarray(time_to_lane_change, dtype=np.float64)
    lk = np.asarray(y_true) == LANE_KEEP
    out = []
    for low, high in zip(edges[:-1], edges[1:]):
        inside = ~lk & (ttlc > low) & (ttlc <= high)
        used = inside | lk
        out.append({'low': low, 'high': high, 'count': int(inside.sum()),
                    'auc': roc_auc(p[used], inside[used]) if inside.any() else float('nan')})
    return out
