"""
Model selection on real recordings: folds over recordings and a common operating point.

Cross-validation on the CommonRoad recordings groups windows by *recording* (vehicle ids of
recording ``k`` are offset by ``k * RECORDING_VEHICLE_ID_STRIDE``), so neighbours seen together
never sit on both sides of a fold. To compare a model with the lateral rule "at the same
false-alarm rate", the model's P(change) threshold is moved until its false-alarm onsets per
vehicle-hour of lane keeping fall to the rule's, and its change recall is read there.
"""

from __future__ import annotations

from lc_predictor.maneuvers import LANE_CHANGE_LEFT, LANE_CHANGE_RIGHT, LANE_KEEP
from lc_predictor.model import metrics
from lc_predictor.model.dataset import shuffled_groups, WindowDataset
from lc_predictor.model.sources import RECORDING_VEHICLE_ID_STRIDE
from lc_predictor.traffic.trajectories import FRAME_PERIOD_S
import numpy as np


def recording_of(vehicle_id: np.ndarray) -> np.ndarray:
    """Return each window's recording index (its vehicle id // ``RECORDING_VEHICLE_ID_STRIDE``)."""
    return np.asarray(vehicle_id, dtype=np.int64) // RECORDING_VEHICLE_ID_STRIDE


def nested_subset(groups: np.ndarray, fraction: float, seed: int) -> np.ndarray:
    """
    Return which rows belong to a seeded draw of ``fraction`` of their groups.

    The groups are shuffled once with ``seed`` and the first ``ceil(fraction * n)`` (at least
    one) are kept, so the draws of one seed are nested: a smaller fraction keeps a subset of a
    larger one's groups.

    :param groups: (N,) group of each row (a recording, a vehicle).
    :param fraction: share of the groups to keep, in (0, 1].
    :param seed: seed of the shuffle.
    :return: bool (N,) mask of the kept groups' rows.
    :raises ValueError: for a fraction outside (0, 1].
    """
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f'fraction {fraction} is not in (0, 1]')
    _, order = shuffled_groups(groups, seed)
    return np.isin(groups, order[:max(1, int(np.ceil(fraction * len(order) - 1e-9)))])


def recording_folds(vehicle_id: np.ndarray, folds: int, seed: int = 0) -> np.ndarray:
    """
    Return each window's fold: the recordings, shuffled with ``seed``, dealt round-robin.

    :param vehicle_id: (N,) vehicle ids with the recording offset.
    :param folds: number of folds (at most the number of recordings).
    :param seed: seed of the shuffle.
    :return: int64 (N,) fold index in 0..folds - 1.
    :raises ValueError: when there are fewer recordings than folds.
    """
    recording = recording_of(vehicle_id)
    ids, order = shuffled_groups(recording, seed)
    if len(ids) < folds:
        raise ValueError(f'{len(ids)} recordings cannot fill {folds} folds')
    fold_of_recording = np.empty(len(ids), dtype=np.int64)
    fold_of_recording[np.searchsorted(ids, order)] = np.arange(len(ids)) % folds
    return fold_of_recording[np.searchsorted(ids, recording)]


def change_decision(probabilities: np.ndarray, threshold: float) -> np.ndarray:
    """
    Return LCL or LCR (the likelier side) where P(change) >= ``threshold``, else LK.

    :param probabilities: (N, 3) P(LCL), P(LCR), P(LK).
    :param threshold: on P(change) = 1 - P(LK).
    :return: int64 (N,) classes.
    """
    p = np.asarray(probabilities, dtype=np.float64)
    side = np.where(p[:, LANE_CHANGE_LEFT] >= p[:, LANE_CHANGE_RIGHT], LANE_CHANGE_LEFT,
                    LANE_CHANGE_RIGHT)
    return np.where(1.0 - p[:, LANE_KEEP] >= threshold, side, LANE_KEEP).astype(np.int64)


def recall_at_false_alarm_rate(probabilities: np.ndarray, data: WindowDataset,
                               rate: float, iterations: int = 30) -> dict:
    """
    Return the change recall at the lowest P(change) threshold whose false alarms are <= rate.

    Raising the threshold only removes alarms, and an alarm removed inside an episode can split
    it, so the onset count is not strictly monotone; the bisection finds a threshold at the
    boundary, and the figures returned are measured at that threshold.

    :param probabilities: (N, 3) predictions of the dataset's windows.
    :param data: the windows (labels, vehicles, end frames, LK stride).
    :param rate: false-alarm onsets per vehicle-hour of lane keeping to stay within.
    :param iterations: bisection steps.
    :return: ``threshold``, ``fa_per_hour``, ``recall`` (right side, all change windows),
        ``target_rate``.
    """
    lc = data.label != LANE_KEEP

    def at(threshold: float) -> tuple[float, float]:
        predicted = change_decision(probabilities, threshold)
        fa = metrics.false_alarm_rate(data.vehicle_id, data.end_frame, data.label, predicted,
                                      stride_frames=data.lk_stride,
                                      frame_period_s=FRAME_PERIOD_S)['per_hour']
        recall = float(np.mean(predicted[lc] == data.label[lc])) if lc.any() else np.nan
        return fa, recall

    low, high = 0.0, 1.0 + 1e-9
    if at(low)[0] <= rate:
        high = low
    else:
        for _ in range(iterations):
            mid = (low + high) / 2.0
            if at(mid)[0] <= rate:
                high = mid
            else:
                low = mid
    fa, recall = at(high)
    return {'threshold': float(high), 'fa_per_hour': float(fa), 'recall': recall,
            'target_rate': float(rate)}
