"""
Labelled windows of per-step features, the vehicle split and the on-disk cache.

A window is a run of consecutive frames (0.1 s apart, ``FRAME_PERIOD_S``) of one target vehicle
that ends at one neighbourhood row, as long as the node's window rule says
(:func:`lc_predictor.model.online.window_length`: ``steps`` = 30 rows once the history is full,
growing to ``steps + restart_steps - 1`` and starting again; ``restart_steps = 1`` gives the
plain 30-step windows); its label and time-to-lane-change are those of
its last row (from ``labels.label_rows`` with horizon H). Windows labelled ``UNDEFINED`` are
dropped. Lane keeping dominates, so LK windows are subsampled with a stride (every
``lk_stride``-th end frame of a vehicle) while every LCL/LCR window is kept; the remaining
imbalance is left in the data by default (so that the predicted probabilities are calibrated on
windows sampled this way); inverse-frequency class weights (:func:`class_weights`) are an
option of the training.

Short histories (a track that has been seen for fewer than ``steps`` frames, as in the 8 s
CommonRoad recordings and in the node's first 3 s of a vehicle) are *padded windows*
(:func:`padded_windows`): right-aligned, the rows before the history start repeat the first real
row, and ``history_length`` says how many trailing rows are real (what the node feeds the model
once a vehicle has ``min_history_steps`` rows).

Windows are stored as row indices into one feature matrix (``steps + restart_steps - 1``
columns, right-aligned, ``history_length`` real rows), so a 15-min section costs the feature
matrix plus that many integers per window. Datasets built from a file are cached in
``cache_dir('model', 'datasets')`` under a hash of the file bytes and the build settings.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
import hashlib
import json
import os
from pathlib import Path
from typing import Any, Callable, Mapping

from lc_predictor.maneuvers import LANE_CHANGE_LEFT, LANE_CHANGE_RIGHT, LANE_KEEP, NUM_CLASSES
from lc_predictor.maneuvers import UNDEFINED
from lc_predictor.model.features import row_features
from lc_predictor.model.online import continues_history, window_capacity, window_length
from lc_predictor.shared_data import cache_dir
from lc_predictor.traffic.trajectories import FRAME_PERIOD_S
import numpy as np

WINDOW_STEPS = 30  # 3 s at FRAME_PERIOD_S
# frames between the starts of a full history's windows (online.window_length): the node carries
# a vehicle's windows forward one LSTM step per frame instead of re-running 30 (issue 14)
WINDOW_RESTART_STEPS = 10


@dataclass
class WindowDataset:
    """Windows of per-step features with their labels, one window per (vehicle, end frame)."""

    features: np.ndarray  # (R, F) float32, per row, not normalised (NaN = invalid)
    feature_names: tuple[str, ...]
    window_rows: np.ndarray  # (N, steps) int64 indices into the rows, oldest first
    label: np.ndarray  # (N,) int64, LCL / LCR / LK
    time_to_lane_change: np.ndarray  # (N,) float64 s, -1 where no change follows
    vehicle_id: np.ndarray  # (N,) int64
    end_frame: np.ndarray  # (N,) int64
    row_lateral_offset: np.ndarray  # (R,) float64 target offset from lane centre, + right (m)
    row_vd: np.ndarray  # (R,) float64 target lateral speed, + right (m/s)
    row_left_lane_exists: np.ndarray  # (R,) bool
    row_right_lane_exists: np.ndarray  # (R,) bool
    horizon_s: float = 3.0
    lk_stride: int = 1
    description: dict = field(default_factory=dict)
    history_length: np.ndarray | None = None  # (N,) real trailing steps; None: all ``steps``
    restart_steps: int = 1  # the window rule's restart period the windows were cut with

    _WINDOW_COLUMNS = ('window_rows', 'label', 'time_to_lane_change', 'vehicle_id', 'end_frame',
                       'history_length')

    def __len__(self) -> int:
        """Return the number of windows."""
        return int(self.label.shape[0])

    @property
    def steps(self) -> int:
        """Return the width of the window array: the longest window, in steps."""
        return int(self.window_rows.shape[1])

    @property
    def window_steps(self) -> int:
        """Return the window rule's full window (30): the width less the restart period."""
        return self.steps - int(self.restart_steps) + 1

    def for_rule(self, steps: int, restart_steps: int) -> WindowDataset:
        """
        Return the windows as a model of another window rule sees them (same rows and labels).

        Sliding windows (``restart_steps`` 1) are the last ``steps`` rows of any longer window;
        other rules must be the dataset's own.

        :raises ValueError: when the windows cannot be re-cut for that rule.
        """
        if (steps, restart_steps) == (self.window_steps, self.restart_steps):
            return self
        if restart_steps != 1 or steps > self.window_steps:
            raise ValueError(f'windows cut for {self.window_steps} steps restarting every '
                             f'{self.restart_steps} cannot be re-cut for {steps} restarting '
                             f'every {restart_steps}')
        return replace(self, window_rows=self.window_rows[:, -steps:],
                       history_length=np.minimum(self.lengths(), steps), restart_steps=1)

    def windows(self, index: np.ndarray | slice | None = None) -> np.ndarray:
        """Return the raw features of the picked windows as (n, steps, F), oldest step first."""
        rows = self.window_rows if index is None else self.window_rows[index]
        return self.features[rows]

    def lengths(self) -> np.ndarray:
        """Return the real (unpadded) trailing steps of each window."""
        if self.history_length is None:
            return np.full(len(self), self.steps, dtype=np.int64)
        return np.asarray(self.history_length, dtype=np.int64)

    def end_rows(self) -> np.ndarray:
        """Return the row index of each window's last step."""
        return self.window_rows[:, -1]

    def select(self, index: np.ndarray) -> WindowDataset:
        """Return the windows picked by a mask or index array (rows are shared)."""
        parts = {f.name: getattr(self, f.name) for f in fields(self)}
        for name in self._WINDOW_COLUMNS:
            if parts[name] is not None:
                parts[name] = parts[name][index]
        return WindowDataset(**parts)

    def project(self, feature_names: tuple[str, ...] | list[str]) -> WindowDataset:
        """Return the dataset restricted to a subset of its features (in the given order)."""
        missing = [n for n in feature_names if n not in self.feature_names]
        if missing:
            raise ValueError(f'features {missing} are not in the dataset')
        columns = [self.feature_names.index(n) for n in feature_names]
        parts = {f.name: getattr(self, f.name) for f in fields(self)}
        parts.update(features=self.features[:, columns], feature_names=tuple(feature_names))
        return WindowDataset(**parts)

    def class_counts(self) -> np.ndarray:
        """Return the number of windows per class (LCL, LCR, LK)."""
        return np.bincount(self.label, minlength=NUM_CLASSES)[:NUM_CLASSES]

    def save(self, path: Path) -> None:
        """Write the dataset to an ``.npz`` file."""
        arrays = {f.name: getattr(self, f.name) for f in fields(self)
                  if f.name not in ('feature_names', 'horizon_s', 'lk_stride', 'description',
                                    'restart_steps')
                  and getattr(self, f.name) is not None}
        meta = {'feature_names': list(self.feature_names), 'horizon_s': self.horizon_s,
                'lk_stride': self.lk_stride, 'description': self.description,
                'restart_steps': int(self.restart_steps)}
        np.savez_compressed(path, meta=np.array(json.dumps(meta)), **arrays)

    @classmethod
    def load(cls, path: Path) -> WindowDataset:
        """Read a dataset written by :meth:`save`."""
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data['meta']))
            arrays = {name: data[name] for name in data.files if name != 'meta'}
        return cls(feature_names=tuple(meta['feature_names']), horizon_s=meta['horizon_s'],
                   lk_stride=meta['lk_stride'], description=meta['description'],
                   restart_steps=int(meta.get('restart_steps', 1)), **arrays)

    @staticmethod
    def concatenate(parts: list[WindowDataset]) -> WindowDataset:
        """Stack datasets of the same layout (vehicle ids must already be distinct)."""
        if not parts:
            raise ValueError('cannot concatenate an empty list of datasets')
        names = parts[0].feature_names
        if any(p.feature_names != names for p in parts):
            raise ValueError('cannot concatenate datasets of different feature layouts')
        if len({(p.steps, p.restart_steps) for p in parts}) > 1:
            raise ValueError('cannot concatenate datasets cut with different window rules')
        offsets = np.cumsum([0] + [p.features.shape[0] for p in parts[:-1]])
        merged = {f.name: getattr(parts[0], f.name) for f in fields(WindowDataset)}
        for name in ('features', 'row_lateral_offset', 'row_vd', 'row_left_lane_exists',
                     'row_right_lane_exists', 'label', 'time_to_lane_change', 'vehicle_id',
                     'end_frame'):
            merged[name] = np.concatenate([getattr(p, name) for p in parts])
        merged['history_length'] = None if all(p.history_length is None for p in parts) else \
            np.concatenate([p.lengths() for p in parts])
        merged['window_rows'] = np.concatenate(
            [p.window_rows + off for p, off in zip(parts, offsets)])
        merged['description'] = {'parts': [p.description for p in parts]}
        return WindowDataset(**merged)


def _consecutive_runs(vehicle_id: np.ndarray, frame: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
    """
    Sort rows by (vehicle, frame) and count each row's run of consecutive frames.

    Consecutive means what the node's history continues over (``continues_history``), so
    training windows and served windows follow one rule.

    :return: the sorting order and, per sorted row, how many consecutive frames of its vehicle
        end there (1 at the start of a track or after a gap).
    """
    vehicle_id = np.asarray(vehicle_id, dtype=np.int64)
    frame = np.asarray(frame, dtype=np.int64)
    order = np.lexsort((frame, vehicle_id))
    v, f = vehicle_id[order], frame[order]
    step_ok = np.zeros(len(order), dtype=bool)
    step_ok[1:] = (v[1:] == v[:-1]) & continues_history(f[:-1], f[1:])
    breaks = np.flatnonzero(~step_ok)
    run_start = np.repeat(breaks, np.diff(np.append(breaks, len(order))))
    return order, np.arange(len(order)) - run_start + 1


def contiguous_windows(vehicle_id: np.ndarray, frame: np.ndarray,
                       steps: int = WINDOW_STEPS) -> np.ndarray:
    """
    Return the row indices of every window of ``steps`` consecutive frames of one vehicle.

    :param vehicle_id: (R,) vehicle of each row.
    :param frame: (R,) frame of each row; (vehicle, frame) pairs must be unique.
    :param steps: window length.
    :return: int64 array (N, steps), oldest row first, windows ordered by (vehicle, end frame).
    """
    order, run_length = _consecutive_runs(vehicle_id, frame)
    ends = np.flatnonzero(run_length >= steps)
    if ends.size == 0:
        return np.zeros((0, steps), dtype=np.int64)
    return order[ends[:, None] + np.arange(-steps + 1, 1)[None, :]]


def padded_windows(vehicle_id: np.ndarray, frame: np.ndarray, steps: int = WINDOW_STEPS,
                   min_steps: int = 10, restart_steps: int = 1
                   ) -> tuple[np.ndarray, np.ndarray]:
    """
    Return right-aligned windows of every row with at least ``min_steps`` frames of history.

    :param vehicle_id: (R,) vehicle of each row.
    :param frame: (R,) frame of each row; (vehicle, frame) pairs must be unique.
    :param steps: the window rule's full window (:func:`~lc_predictor.model.online.
        window_length`).
    :param min_steps: fewest consecutive frames (ending at the row) for a window.
    :param restart_steps: the window rule's restart period (1: windows of at most ``steps``).
    :return: row indices (N, steps + restart_steps - 1), oldest first, the rows before the
        window's start repeating its first row; and the window length (N,). Windows are
        ordered by (vehicle, end frame).
    """
    width = window_capacity(steps, restart_steps)
    order, run_length = _consecutive_runs(vehicle_id, frame)
    ends = np.flatnonzero(run_length >= max(int(min_steps), 1))
    if ends.size == 0:
        return np.zeros((0, width), dtype=np.int64), np.zeros(0, dtype=np.int64)
    length = window_length(run_length[ends], steps, restart_steps)
    offsets = np.arange(-width + 1, 1)[None, :]
    sorted_rows = np.maximum(ends[:, None] + offsets, (ends - length + 1)[:, None])
    return order[sorted_rows], length.astype(np.int64)


def build_windows(nbh: Any, characteristics: Any,
                  label: np.ndarray, time_to_lane_change: np.ndarray,
                  feature_names: tuple[str, ...] | list[str], *, steps: int = WINDOW_STEPS,
                  lk_stride: int = 10, horizon_s: float = 3.0,
                  description: dict | None = None,
                  min_steps: int | None = None,
                  restart_steps: int = 1) -> WindowDataset:
    """
    Cut labelled windows out of a neighbourhood table.

    :param nbh: ``Neighbourhoods`` (rows of (frame, target)).
    :param characteristics: the estimator's per-row arrays, or ``None`` for sensing-only layouts.
    :param label: (N,) per-row label (LCL / LCR / LK / UNDEFINED) from ``labels.label_rows``.
    :param time_to_lane_change: (N,) per-row seconds to the change, -1 when none follows.
    :param feature_names: the layout's feature names.
    :param steps: the window rule's full window.
    :param lk_stride: keep the LK windows whose end frame is a multiple of this stride.
    :param horizon_s: label horizon, recorded with the data.
    :param description: free-form provenance, recorded with the data.
    :param min_steps: ``None``: full windows only; else also padded windows of at least this
        many steps of history (:func:`padded_windows`).
    :param restart_steps: the window rule's restart period (the model's; 1: plain windows).
    :return: the windows (UNDEFINED ones dropped).
    """
    vehicle = np.asarray(nbh.ids[:, 0], dtype=np.int64)
    frame = np.asarray(nbh.frame, dtype=np.int64)
    if min_steps is None and restart_steps == 1:
        rows, length = contiguous_windows(vehicle, frame, steps), None
    else:
        rows, length = padded_windows(vehicle, frame, steps,
                                      steps if min_steps is None else min_steps, restart_steps)
    end = rows[:, -1] if len(rows) else np.zeros(0, dtype=np.int64)
    lab = np.asarray(label, dtype=np.int64)[end]
    keep = (lab != UNDEFINED) & (
        (lab == LANE_CHANGE_LEFT) | (lab == LANE_CHANGE_RIGHT)
        | ((lab == LANE_KEEP) & (frame[end] % max(int(lk_stride), 1) == 0)))
    rows, end = rows[keep], end[keep]
    length = None if length is None else length[keep]
    return WindowDataset(
        features=row_features(nbh, characteristics, tuple(feature_names)),
        feature_names=tuple(feature_names),
        window_rows=rows,
        label=np.asarray(label, dtype=np.int64)[end],
        time_to_lane_change=np.asarray(time_to_lane_change, dtype=np.float64)[end],
        vehicle_id=vehicle[end],
        end_frame=frame[end],
        row_lateral_offset=np.asarray(nbh.lateral_offset[:, 0], dtype=np.float64),
        row_vd=np.asarray(nbh.vd[:, 0], dtype=np.float64),
        row_left_lane_exists=np.asarray(nbh.left_lane_exists, dtype=bool),
        row_right_lane_exists=np.asarray(nbh.right_lane_exists, dtype=bool),
        horizon_s=float(horizon_s),
        lk_stride=int(lk_stride),
        description=dict(description or {}, frame_period_s=FRAME_PERIOD_S),
        history_length=length,
        restart_steps=int(restart_steps),
    )


def shuffled_groups(groups: np.ndarray, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Return the distinct groups (sorted) and the same groups in a ``seed``-shuffled order."""
    ids = np.unique(groups)
    return ids, ids[np.random.default_rng(seed).permutation(len(ids))]


def split_vehicles(vehicle_id: np.ndarray, fraction: float = 0.75,
                   seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """
    Split the windows by vehicle: no vehicle has windows on both sides.

    :param vehicle_id: (N,) vehicle of each window.
    :param fraction: share of vehicles on the first side (rounded, at least one each side when
        there are two vehicles or more).
    :param seed: seed of the permutation of the sorted vehicle ids.
    :return: boolean masks (first, second) over the windows.
    """
    ids, shuffled = shuffled_groups(vehicle_id, seed)
    n_first = int(round(fraction * len(ids)))
    if len(ids) >= 2:
        n_first = min(max(n_first, 1), len(ids) - 1)
    first = np.isin(vehicle_id, shuffled[:n_first])
    return first, ~first


def class_weights(label: np.ndarray) -> np.ndarray:
    """
    Return inverse-frequency class weights, normalised to a count-weighted mean of 1.

    :param label: (N,) class of each training window.
    :return: float32 (3,) weights; a class without windows gets weight 0.
    """
    counts = np.bincount(np.asarray(label, dtype=np.int64), minlength=NUM_CLASSES)[:NUM_CLASSES]
    present = counts > 0
    weights = np.zeros(NUM_CLASSES)
    weights[present] = counts.sum() / (present.sum() * counts[present])
    return weights.astype(np.float32)


def dataset_key(path: Path | None, settings: Mapping[str, Any]) -> str:
    """Return a hash of an input file's bytes and the build settings."""
    digest = hashlib.sha256()
    if path is not None:
        with open(path, 'rb') as stream:
            for chunk in iter(lambda: stream.read(1 << 20), b''):
                digest.update(chunk)
    digest.update(json.dumps(dict(settings), sort_keys=True, default=str).encode())
    return digest.hexdigest()[:20]


def cached_dataset(path: Path | None, settings: Mapping[str, Any],
                   build: Callable[[], WindowDataset]) -> WindowDataset:
    """
    Load a dataset from the cache, or build and cache it.

    :param path: the input file (its bytes are part of the key), or ``None``.
    :param settings: every build setting (layout, horizon, stride, estimator config...).
    :param build: builds the dataset on a cache miss.
    :return: the dataset.
    """
    target = cache_dir('model', 'datasets') / f'{dataset_key(path, settings)}.npz'
    if target.exists():
        return WindowDataset.load(target)
    data = build()
    partial = target.with_name(f'{target.stem}.{os.getpid()}.partial.npz')
    data.save(partial)
    os.replace(partial, target)  # atomic: a concurrent reader never sees half a file
    return data
