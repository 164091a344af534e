"""
The nodes' per-frame processing without ROS: objects -> neighbourhoods -> characteristics -> LSTM.

Each frame goes through exactly what the three nodes do with one tracker message (the same core
calls in the same order and with the same defaults), so a table of traffic can be predicted
offline and the ROS path can be checked against it: a regression that loses frames or
misaligns stamps shows as a difference. Also useful on its own, to run the method over a file.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from lc_predictor.bag.convert import frame_slices
from lc_predictor.estimation.characteristics import CharacteristicsTracker
from lc_predictor.estimation.estimator import EstimatorConfig
from lc_predictor.maneuvers import CLASS_NAMES, NUM_CLASSES, UNDEFINED
from lc_predictor.model import metrics
from lc_predictor.model.features import row_features
from lc_predictor.model.inference import Predictor
from lc_predictor.model.online import FeatureHistory
from lc_predictor.traffic.neighbourhood import build_neighbourhoods
from lc_predictor.traffic.tracked_objects import (LaneGeometry, ObjectFrame, sanitize_objects,
                                                  to_trajectories)
from lc_predictor.traffic.trajectories import FRAME_PERIOD_S, Trajectories
import numpy as np
import torch

DEFAULT_MODEL = Path(__file__).resolve().parent / 'models' / 'lane_change_lstm.pt'


@dataclass
class PredictionTable:
    """One row per predicted (vehicle, frame)."""

    vehicle_id: np.ndarray
    frame: np.ndarray
    probabilities: np.ndarray  # (N, 3) [LCL, LCR, LK]
    history_length: np.ndarray

    def __len__(self) -> int:
        """Return the number of predictions."""
        return int(self.vehicle_id.shape[0])


def characteristics_dict(result) -> dict[str, np.ndarray]:
    """Return a Characteristics result as the arrays the features read (as the node sends)."""
    return {'time_headway': result.time_headway, 'max_acceleration': result.max_acceleration,
            'incentive_left': result.incentive_left, 'incentive_right': result.incentive_right,
            'idm_valid': result.idm_valid}


def objects_of(traj: Trajectories, rows: np.ndarray) -> ObjectFrame:
    """Return rows of a table as a tracker message's objects (what the bag converter writes)."""
    n = rows.size
    return ObjectFrame(ids=traj.vehicle_id[rows], is_host=np.zeros(n, bool), s=traj.s[rows],
                       d=traj.d[rows], v=traj.v[rows], vd=traj.vd[rows],
                       has_vd=np.ones(n, bool), a=traj.a[rows], has_a=np.ones(n, bool),
                       length=traj.length[rows].astype(np.float32),
                       width=traj.width[rows].astype(np.float32), lane=traj.lane[rows])


class OfflinePipeline:
    """The three nodes' state and per-frame processing, in one object."""

    def __init__(self, predictor: Predictor, geometry: LaneGeometry = LaneGeometry(), *,
                 config: EstimatorConfig = EstimatorConfig(), politeness: float = 0.35,
                 b_safe: float = 4.0, estimator_forget_s: float = 1.0,
                 predictor_forget_s: float = 2.0, min_history_steps: int = 10) -> None:
        """Create the per-vehicle state of estimator and predictor (node defaults)."""
        self.predictor = predictor
        self.geometry = geometry
        self.min_history_steps = min_history_steps
        self._tracker = CharacteristicsTracker(config, politeness=politeness, b_safe=b_safe,
                                               stale_after_s=estimator_forget_s)
        self._history = FeatureHistory(len(predictor.feature_names), predictor.steps,
                                       max_gap_frames=2)
        self._forget_frames = int(round(predictor_forget_s / FRAME_PERIOD_S))

    def step(self, objects: ObjectFrame, time_s: float
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Process one frame; return predicted ids, probabilities (M, 3) and history lengths."""
        frame, _ = sanitize_objects(objects, self.geometry)
        traj = to_trajectories(frame, time_s)
        nbh = build_neighbourhoods(traj, self.geometry.lane_count,
                                   lane_width_m=self.geometry.lane_width_m,
                                   target_ids=frame.ids[~frame.is_host])
        chars = characteristics_dict(self._tracker.step(nbh))
        frame_index = int(round(time_s / FRAME_PERIOD_S))
        rows = row_features(nbh, chars, self.predictor.feature_names)
        self._history.push(frame_index, nbh.target_id, rows)
        self._history.drop_stale(frame_index, self._forget_frames)
        windows, length = self._history.windows(nbh.target_id)
        ready = length >= self.min_history_steps
        probabilities = self.predictor.predict(windows[ready], length[ready])
        return nbh.target_id[ready], probabilities, length[ready]


def predict_traffic(traj: Trajectories, model_path: Path = DEFAULT_MODEL,
                    geometry: LaneGeometry = LaneGeometry()) -> PredictionTable:
    """Run the whole method over a table of traffic, frame by frame, as the nodes would."""
    torch.set_num_threads(1)  # as the predictor node does (see its torch_threads parameter)
    pipeline = OfflinePipeline(Predictor.from_checkpoint(model_path), geometry)
    parts: list[tuple] = []
    for frame, rows in frame_slices(traj):
        ids, p, length = pipeline.step(objects_of(traj, rows), float(traj.time_s[rows[0]]))
        parts.append((ids, np.full(ids.shape[0], frame), p, length))
    if not parts:
        return PredictionTable(np.zeros(0, np.int64), np.zeros(0, np.int64),
                               np.zeros((0, NUM_CLASSES)), np.zeros(0, np.int64))
    return PredictionTable(*(np.concatenate([part[k] for part in parts]) for k in range(4)))


def score_table(pred: PredictionTable, truth_vehicle: np.ndarray, truth_frame: np.ndarray,
                truth_label: np.ndarray) -> dict:
    """Score predictions against per-(vehicle, frame) labels (UNDEFINED rows are left out)."""
    key = {(int(v), int(f)): int(lab) for v, f, lab in
           zip(truth_vehicle.tolist(), truth_frame.tolist(), truth_label.tolist())}
    label = np.array([key.get((int(v), int(f)), UNDEFINED)
                      for v, f in zip(pred.vehicle_id.tolist(), pred.frame.tolist())])
    use = label != UNDEFINED
    y, p = label[use], pred.probabilities[use]
    out = metrics.classification_scores(y, p.argmax(axis=1))
    out['auc'] = [metrics.roc_auc(p[:, c], y == c) for c in range(NUM_CLASSES)]
    out['scored'] = int(use.sum())
    out['classes'] = list(CLASS_NAMES)
    return out
