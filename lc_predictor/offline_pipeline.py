"""
The nodes' per-frame processing without ROS: the same stage objects, fed from a table.

:class:`~lc_predictor.stages.PipelineStage` (the fused node's core) is stepped once per frame of
a table of traffic, so the method can be run over a file and the ROS path can be checked against
it: a regression that loses frames or misaligns stamps shows as a difference. This module has no
per-frame rule of its own; it only turns table rows into tracker objects and collects outputs.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from lc_predictor.bag.convert import frame_slices
from lc_predictor.maneuvers import CLASS_NAMES, NUM_CLASSES, UNDEFINED
from lc_predictor.model import metrics
from lc_predictor.model.inference import Predictor
from lc_predictor.stages import (AdapterSettings, EstimatorSettings, PipelineStage,
                                 PredictorSettings)
from lc_predictor.stages.defaults import DEFAULT_MODEL
from lc_predictor.traffic.tracked_objects import LaneGeometry, ObjectFrame
from lc_predictor.traffic.trajectories import Trajectories
import numpy as np
import torch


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


def objects_of(traj: Trajectories, rows: np.ndarray,
               lane_counts: np.ndarray | None = None) -> ObjectFrame:
    """
    Return rows of a table as a tracker message's objects (what the bag converter writes).

    :param lane_counts: lanes side by side at each row of ``traj`` (0 or None: unknown).
    """
    n = rows.size
    counts = None if lane_counts is None else np.asarray(lane_counts)[rows]
    return ObjectFrame(ids=traj.vehicle_id[rows], is_host=np.zeros(n, bool), s=traj.s[rows],
                       d=traj.d[rows], v=traj.v[rows], vd=traj.vd[rows],
                       has_vd=np.ones(n, bool), a=traj.a[rows], has_a=np.ones(n, bool),
                       length=traj.length[rows].astype(np.float32),
                       width=traj.width[rows].astype(np.float32), lane=traj.lane[rows],
                       lane_count=counts)


def predict_traffic(traj: Trajectories, model_path: Path = DEFAULT_MODEL,
                    geometry: LaneGeometry = LaneGeometry(), *,
                    estimator: EstimatorSettings = EstimatorSettings(),
                    prediction: PredictorSettings = PredictorSettings(),
                    lane_counts: np.ndarray | None = None) -> PredictionTable:
    """
    Run the whole method over a table of traffic, frame by frame, as the fused node does.

    :param lane_counts: lanes side by side at each row (e.g. ``RoadProjection.lane_count_at``
        of the lane map, as map-frame input has them); None: ``geometry.lane_count`` for all.
    """
    torch.set_num_threads(1)  # as the predictor node does (see its torch_threads parameter)
    pipeline = PipelineStage(Predictor.from_checkpoint(model_path), AdapterSettings(geometry),
                             estimator, prediction)
    parts: list[tuple] = []
    for _, rows in frame_slices(traj):
        objects = objects_of(traj, rows, lane_counts)
        for out in pipeline.step(objects, float(traj.time_s[rows[0]])).outputs:
            p = out.predictor
            parts.append((p.vehicle_ids, np.full(p.vehicle_ids.shape[0], p.frame),
                          p.probabilities, p.history_length))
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
