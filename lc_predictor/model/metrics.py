"""
Classification metrics of lane-change predictions, in numpy (sklearn is not installed).

Per class c (one-vs-rest): precision = TP / (TP + FP), recall = TP / (TP + FN),
F1 = 2 P R / (P + R) (0 when undefined); macro-F1 is their unweighted mean. ROC curves sweep a
threshold over the class probability; AUC is the trapezoidal area under (FPR, TPR), which equals
the Mann-Whitney probability that a random positive scores above a random negative (ties 1/2).
The multi-class Brier score is mean_i sum_c (p_ic - [y_i = c])^2 (0 perfect, 2 worst).
Confidence intervals are percentile intervals of a cluster bootstrap over vehicles (windows of
one vehicle are strongly correlated, and lane-change events are few).
The false-alarm rate counts alarm onsets (a window of true LK predicted LCL/LCR whose previous
window of the same vehicle was not an alarm) per hour of lane keeping.
"""

from __future__ import annotations

from typing import Callable

from lc_predictor.maneuvers import LANE_KEEP, NUM_CLASSES
import numpy as np

SECONDS_PER_HOUR = 3600.0


def confusion_matrix(y_true: np.ndarray, y_pred: np.ndarray,
                     n_classes: int = NUM_CLASSES) -> np.ndarray:
    """Return counts (n_classes, n_classes): row = true class, column = predicted class."""
    y_true = np.asarray(y_true, dtype=np.int64)
    y_pred = np.asarray(y_pred, dtype=np.int64)
    return np.bincount(y_true * n_classes + y_pred,
                       minlength=n_classes * n_classes).reshape(n_classes, n_classes)


def _ratio(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    num = np.asarray(num, dtype=np.float64)
    return np.divide(num, den, out=np.zeros_like(num), where=np.asarray(den) > 0)


def classification_scores(y_true: np.ndarray, y_pred: np.ndarray,
                          n_classes: int = NUM_CLASSES) -> dict:
    """
    Return accuracy, per-class precision / recall / F1 / support and macro-F1.

    :param y_true: (N,) true classes.
    :param y_pred: (N,) predicted classes.
    :param n_classes: number of classes.
    :return: a JSON-ready dict of floats and lists.
    """
    cm = confusion_matrix(y_true, y_pred, n_classes)
    tp = np.diag(cm).astype(np.float64)
    precision = _ratio(tp, cm.sum(axis=0))
    recall = _ratio(tp, cm.sum(axis=1))
    f1 = _ratio(2 * precision * recall, precision + recall)
    return {
        'accuracy': float(tp.sum() / max(cm.sum(), 1)),
        'precision': precision.tolist(),
        'recall': recall.tolist(),
        'f1': f1.tolist(),
        'support': cm.sum(axis=1).tolist(),
        'macro_f1': float(f1.mean()),
        'confusion': cm.tolist(),
    }


def roc_curve(score: np.ndarray, positive: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Return the ROC curve (fpr, tpr, thresholds) of scores against binary truth.

    Thresholds are the distinct scores in decreasing order after a leading +inf; point k
    classifies ``score >= thresholds[k]`` as positive.
    """
    score = np.asarray(score, dtype=np.float64)
    positive = np.asarray(positive, dtype=bool)
    order = np.argsort(-score, kind='stable')
    s, pos = score[order], positive[order]
    last_of_value = np.flatnonzero(np.append(np.diff(s) != 0, True))
    tps = np.concatenate([[0], np.cumsum(pos)[last_of_value]])
    fps = np.concatenate([[0], np.cumsum(~pos)[last_of_value]])
    n_pos, n_neg = pos.sum(), (~pos).sum()
    tpr = tps / n_pos if n_pos else np.full(tps.shape, np.nan)
    fpr = fps / n_neg if n_neg else np.full(fps.shape, np.nan)
    return fpr, tpr, np.concatenate([[np.inf], s[last_of_value]])


def auc(fpr: np.ndarray, tpr: np.ndarray) -> float:
    """Return the trapezoidal area under a curve given by increasing x = fpr."""
    return float(np.trapezoid(tpr, fpr))


def roc_auc(score: np.ndarray, positive: np.ndarray) -> float:
    """Return the ROC AUC (NaN when one side is empty)."""
    positive = np.asarray(positive, dtype=bool)
    if positive.all() or not positive.any():
        return float('nan')
    return auc(*roc_curve(score, positive)[:2])


def brier_score(probabilities: np.ndarray, y_true: np.ndarray) -> float:
    """Return the multi-class Brier score of (N, C) probabilities."""
    p = np.asarray(probabilities, dtype=np.float64)
    onehot = np.eye(p.shape[1])[np.asarray(y_true, dtype=np.int64)]
    return float(np.mean(np.sum((p - onehot) ** 2, axis=1)))


def reliability(probability: np.ndarray, positive: np.ndarray,
                bins: int = 10) -> dict:
    """
    Return the reliability diagram data of one class's probabilities.

    :param probability: (N,) predicted probability of the class.
    :param positive: (N,) whether the class is true.
    :param bins: equal-width probability bins on [0, 1].
    :return: per bin the mean predicted probability, the observed frequency (NaN when empty)
        and the count, plus the expected calibration error (count-weighted mean gap).
    """
    p = np.asarray(probability, dtype=np.float64)
    y = np.asarray(positive, dtype=np.float64)
    which = np.clip((p * bins).astype(np.int64), 0, bins - 1)
    count = np.bincount(which, minlength=bins).astype(np.float64)
    mean_p = _ratio(np.bincount(which, weights=p, minlength=bins), count)
    observed = _ratio(np.bincount(which, weights=y, minlength=bins), count)
    mean_p[count == 0] = np.nan
    observed[count == 0] = np.nan
    used = count > 0
    ece = float(np.sum(count[used] * np.abs(mean_p[used] - observed[used])) / max(len(p), 1))
    return {'mean_predicted': mean_p.tolist(), 'observed': observed.tolist(),
            'count': count.astype(int).tolist(), 'ece': ece}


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
