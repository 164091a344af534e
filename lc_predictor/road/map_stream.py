"""
Road-frame recordings replayed as a map-frame tracker stream, and the map-frame prediction path.

:func:`map_stream` rebuilds x, y, yaw, velocity and acceleration of every row of a road-frame
table on a lane map (:func:`~lc_predictor.road.map_objects.from_road_frame`) and publishes them
as a tracker at another rate would: messages every ``1 / rate_hz`` with uniform stamp jitter and
randomly dropped messages, each vehicle reported over the same span of time as in the table
(in every message within half an input period of one of its rows; states between rows
interpolated on a C1 cubic through them or linearly, beyond them extrapolated linearly; the
acceleration vector is the derivative of that velocity path, as a tracker estimates it).
:func:`predict_map_stream` runs such a stream through projection, resampling and the
pipeline; :func:`compare_predictions` measures it against the road-frame 10 Hz path
(:func:`lc_predictor.offline_pipeline.predict_traffic`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

from lc_predictor.maneuvers import NUM_CLASSES
from lc_predictor.model.inference import Predictor
from lc_predictor.offline_pipeline import objects_of, PredictionTable
from lc_predictor.road.map_objects import (ConversionReport, from_road_frame, MapInput,
                                           MapObjects)
from lc_predictor.road.projection import RoadProjection
from lc_predictor.road.resampling import ResamplerConfig, ResampleReport
from lc_predictor.stages import AdapterSettings, PipelineStage
from lc_predictor.stages.defaults import DEFAULT_MODEL
from lc_predictor.traffic.tracked_objects import LaneGeometry
from lc_predictor.traffic.trajectories import Trajectories
import numpy as np
import torch

_POSE_VELOCITY = ('x', 'y', 'yaw', 'vx', 'vy')
_STATE = _POSE_VELOCITY + ('ax', 'ay')
_TIE_S = 1e-6  # s: stamps closer than this are the same time


def _segment(t: np.ndarray, at: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return per query time its sample interval i (end ones beyond), width h, u = (at-t_i)/h."""
    i = np.clip(np.searchsorted(t, at) - 1, 0, t.size - 2)
    h = t[i + 1] - t[i]
    return i, h, (at - t[i]) / h


Segment = tuple[np.ndarray, np.ndarray, np.ndarray]


def _interpolate(t: np.ndarray, f: np.ndarray, at: np.ndarray, cubic: bool,
                 segment: Segment | None = None) -> np.ndarray:
    """
    Return f(at) from samples (t, f): piecewise cubic Hermite or linear, linear beyond the ends.

    The cubic takes central-difference slopes (Catmull-Rom): a C1 path through the samples, as
    a car moves; the linear one has kinks at every sample. ``segment``: :func:`_segment` of
    (t, at), when the caller has it.
    """
    if t.size < 2:
        return np.full(at.size, f[0])
    i, h, u = _segment(t, at) if segment is None else segment
    linear = f[i] + u * (f[i + 1] - f[i])
    if not cubic or t.size < 3:
        return linear
    slope = np.gradient(f, t)
    m0, m1 = slope[i] * h, slope[i + 1] * h
    u2, u3 = u * u, u * u * u
    hermite = ((2 * u3 - 3 * u2 + 1) * f[i] + (u3 - 2 * u2 + u) * m0
               + (-2 * u3 + 3 * u2) * f[i + 1] + (u3 - u2) * m1)
    before, after = u < 0.0, u > 1.0
    return np.where(before, f[0] + (at - t[0]) * slope[0],
                    np.where(after, f[-1] + (at - t[-1]) * slope[-1], hermite))


def _rate(t: np.ndarray, f: np.ndarray, at: np.ndarray, cubic: bool,
          segment: Segment | None = None) -> np.ndarray:
    """Return the time derivative at ``at`` of the path that :func:`_interpolate` draws."""
    if t.size < 2:
        return np.zeros(at.size)
    i, h, u = _segment(t, at) if segment is None else segment
    linear = (f[i + 1] - f[i]) / h
    if not cubic or t.size < 3:
        return linear
    slope = np.gradient(f, t)
    u2 = u * u
    hermite = ((6 * u2 - 6 * u) * (f[i] - f[i + 1]) / h + (3 * u2 - 4 * u + 1) * slope[i]
               + (3 * u2 - 2 * u) * slope[i + 1])
    return np.where(u < 0.0, slope[0], np.where(u > 1.0, slope[-1], hermite))


def map_stream(traj: Trajectories, road: RoadProjection, rate_hz: float, *,
               jitter_s: float = 0.02, drop: float = 0.02, seed: int = 0, cubic: bool = True
               ) -> Iterator[tuple[float, MapObjects]]:
    """
    Yield (stamp, map objects) of a tracker at rate_hz that observes the table's vehicles.

    :param traj: road-frame rows at FRAME_PERIOD_S (s, d, lane, v, vd, a, size)
    :param road: the lane map's projection the rows were made with
    :param rate_hz: the tracker's rate
    :param jitter_s: stamps are nominal plus uniform noise in [-jitter_s, jitter_s]
    :param drop: probability that a message is lost
    :param seed: of the jitter and the drops
    :param cubic: states between rows on a C1 cubic through them (else linear, with kinks)
    :return: messages in arrival (nominal) order; lost ones are left out
    """
    rng = np.random.default_rng(seed)
    srt = traj.sorted_by_vehicle()
    rebuilt = from_road_frame(road, objects_of(srt, np.arange(len(srt))))
    period = 1.0 / rate_hz
    half = 0.5 * period
    nominal = np.arange(np.floor((srt.time_s.min() - half) / period),
                        np.ceil((srt.time_s.max() + half) / period) + 1) * period
    stamps = nominal + rng.uniform(-jitter_s, jitter_s, nominal.size)
    lost = rng.random(nominal.size) < drop
    rows_of: list[list[tuple[int, dict[str, np.ndarray]]]] = [[] for _ in nominal]
    bounds = np.flatnonzero(np.diff(srt.vehicle_id)) + 1
    for rows in np.split(np.arange(len(srt)), bounds):
        t = srt.time_s[rows]
        # within half a period of a row, both ends closed (with a rounding margin): at 12.5 Hz
        # every fourth row lies exactly half a period from a nominal stamp, which a half-open
        # test included or not by floating-point rounding
        seen = np.flatnonzero((nominal >= t[0] - half - _TIE_S)
                              & (nominal <= t[-1] + half + _TIE_S))
        at = stamps[seen]
        segment = _segment(t, at) if t.size >= 2 else None  # shared by every column
        values = {}
        for name in _POSE_VELOCITY:
            column = getattr(rebuilt, name)[rows]
            values[name] = _interpolate(t, np.unwrap(column) if name == 'yaw' else column, at,
                                        cubic, segment)
        # the acceleration is the time derivative of the reported velocity's own path (as a
        # tracker estimates it: consistent with the velocities, lateral part included)
        for name in ('x', 'y'):
            values[f'a{name}'] = _rate(t, getattr(rebuilt, f'v{name}')[rows], at, cubic,
                                       segment)
        for j, m in enumerate(seen):
            rows_of[m].append((int(rows[0]), {k: v[j] for k, v in values.items()}))
    for m, entries in enumerate(rows_of):
        if lost[m]:
            continue
        first = np.array([r for r, _ in entries], dtype=np.int64)
        objects = rebuilt.select(first)
        for name in _STATE:
            setattr(objects, name, np.array([e[name] for _, e in entries], dtype=np.float64))
        yield float(stamps[m]), objects


@dataclass
class MapPathResult:
    """Predictions of the map-frame path with what the projection and resampler counted."""

    predictions: PredictionTable
    resampling: ResampleReport
    conversion: ConversionReport


def predict_map_stream(messages: Iterator[tuple[float, MapObjects]], road: RoadProjection,
                       model_path: Path = DEFAULT_MODEL, geometry: LaneGeometry = LaneGeometry(),
                       config: ResamplerConfig = ResamplerConfig()) -> MapPathResult:
    """
    Project, resample and predict a map-frame stream, grid frame by grid frame.

    :param messages: (stamp, map objects) in arrival order
    :param road: the lane map's projection
    :param model_path: checkpoint of the LSTM
    :param geometry: lane layout of the adapter
    :param config: resampler limits
    """
    torch.set_num_threads(1)  # as the predictor node does
    pipeline = PipelineStage(Predictor.from_checkpoint(model_path), AdapterSettings(geometry))
    adapter = MapInput(road, config)
    parts: list[tuple] = []
    for stamp, objects in messages:
        for time_s, grid in adapter.push(stamp, objects):
            for out in pipeline.step(grid, time_s).outputs:
                p = out.predictor
                parts.append((p.vehicle_ids, np.full(p.vehicle_ids.shape[0], p.frame),
                              p.probabilities, p.history_length))
    if parts:
        table = PredictionTable(*(np.concatenate([part[k] for part in parts])
                                  for k in range(4)))
    else:
        table = PredictionTable(np.zeros(0, np.int64), np.zeros(0, np.int64),
                                np.zeros((0, NUM_CLASSES)), np.zeros(0, np.int64))
    return MapPathResult(table, adapter.resampler.report, adapter.conversion)


def compare_predictions(reference: PredictionTable, other: PredictionTable,
                        tolerance: float = 0.02) -> dict[str, float]:
    """
    Match predictions by (vehicle, frame) and measure the largest class-probability difference.

    :return: counts of reference rows, matched, missing (in reference only) and extra rows,
        the share of matched rows with max |dp| <= tolerance, and dp percentiles
    """
    def keys(table: PredictionTable) -> dict[tuple[int, int], int]:
        return {(int(v), int(f)): i for i, (v, f) in
                enumerate(zip(table.vehicle_id.tolist(), table.frame.tolist()))}

    ref, oth = keys(reference), keys(other)
    common = [k for k in ref if k in oth]
    if common:
        dp = np.abs(reference.probabilities[[ref[k] for k in common]]
                    - other.probabilities[[oth[k] for k in common]]).max(axis=1)
    else:
        dp = np.zeros(0)
    return {'reference': len(ref), 'matched': len(common), 'missing': len(ref) - len(common),
            'extra': len(oth) - len(common),
            'share_within': float(np.mean(dp <= tolerance)) if dp.size else float('nan'),
            'dp_p50': float(np.percentile(dp, 50)) if dp.size else float('nan'),
            'dp_p99': float(np.percentile(dp, 99)) if dp.size else float('nan'),
            'dp_max': float(dp.max()) if dp.size else float('nan')}
