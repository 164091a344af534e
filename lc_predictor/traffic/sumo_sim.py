"""
Run a generated SUMO highway scenario with libsumo and record it as NGSIM-like trajectories.

Every 0.1 s step, each vehicle inside the observed area is recorded from its SUMO lane and its
positions on it (not from x/y and the heading: SUMO turns a car that moves sideways at low speed
almost across the road, so the heading is no measure of the body's axis): ``s`` = x of the lane
start + position of the front bumper along the lane - x of the start of the observed area (all
lanes are straight along +x), ``d`` = -y of the lane centre - the lateral offset in the lane
(lanes are spread to the right of y = 0, so d is the distance of the vehicle centre from the
left road edge, positive right), ``v``/``a`` = SUMO's speed and acceleration, and the lane in
NGSIM numbering (1 = leftmost, 7 = the on-ramp lane) from the lane's centre line (SUMO switches
the lane id half-way through a continuous lane change, so it agrees with ``d``). ``vd`` is the
central difference of ``d``. Everything is SI; the NGSIM
writer converts to feet at the edge. Vehicles on the ramp edge itself (outside the road's
lateral extent) are not recorded; they appear when they reach the auxiliary lane 7.

CLI: ``python -m lc_predictor.traffic.sumo_sim --minutes 10 --seed 1 --out DIR`` writes
DIR/trajectories.txt (NGSIM), DIR/ground_truth.csv and DIR/summary.json.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, fields
import json
import math
from pathlib import Path
import sys
import tempfile
import time
from typing import Callable

from lc_predictor.traffic import ngsim
from lc_predictor.traffic.labels import exposure, lane_change_events, LEFT, MERGE, RIGHT
from lc_predictor.traffic.smoothing import segment_starts
from lc_predictor.traffic.sumo_scenario import (build_scenario, find_sumo_binary, RAMP_EDGE,
                                                RAMP_LANE, ScenarioConfig, write_ground_truth_csv)
from lc_predictor.traffic.trajectories import (FRAME_PERIOD_S, LANE_WIDTH_M, Trajectories,
                                               UNKNOWN_LANE)
import libsumo
import numpy as np
from traci import constants as tc

_SUBSCRIBED = (tc.VAR_LANE_ID, tc.VAR_LANEPOSITION, tc.VAR_LANEPOSITION_LAT, tc.VAR_SPEED,
               tc.VAR_ACCELERATION)
WANDER_STREAM = 12  # the wander's generator is default_rng([seed, WANDER_STREAM])
WANDER_MAX_M = 0.5
LATERAL_BAND_M = 0.5  # "at a lane centre": within this of it (lane-change start and end)
LATERAL_SPEED_SPAN_S = 1.0  # lateral speed for the statistics: d difference over this span
KEEP_MARGIN_S = 3.0  # in-lane rows are this far from every lane change of their vehicle
MIN_KEEP_S = 3.0  # a vehicle's in-lane spread needs this much lane keeping


@dataclass
class SimulationResult:
    """Recorded trajectories, the drivers' ground truth and run figures."""

    trajectories: Trajectories
    ground_truth: dict[str, np.ndarray]
    config: ScenarioConfig
    wall_time_s: float
    n_departed: int


def _lane_geometry(config: ScenarioConfig) -> dict[str, tuple[float, float, int]]:
    """Map every SUMO lane id to (x of its start, d of its centre, NGSIM lane number)."""
    geometry = {}
    for lane_id in libsumo.lane.getIDList():
        shape = libsumo.lane.getShape(lane_id)
        d = -float(np.mean([p[1] for p in shape]))
        geometry[lane_id] = (float(shape[0][0]), d,
                             int(math.floor(d / config.lane_width_m)) + 1)
    return geometry


def _lateral_speed(vehicle_id: np.ndarray, time_s: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Return the rate of ``d`` per vehicle (rows sorted by vehicle, then time)."""
    vd = np.zeros_like(d)
    for start, stop in _runs(vehicle_id):
        if stop - start >= 2:
            vd[start:stop] = np.gradient(d[start:stop], time_s[start:stop])
    return vd


def _runs(keys: np.ndarray) -> list[tuple[int, int]]:
    """Return (start, stop) of the runs of equal consecutive values."""
    if keys.size == 0:
        return []
    cut = np.flatnonzero(np.diff(keys)) + 1
    starts = np.concatenate([[0], cut])
    stops = np.concatenate([cut, [keys.size]])
    return list(zip(starts.tolist(), stops.tolist()))


def simulate(config: ScenarioConfig, work_dir: Path | None = None,
             progress: Callable[[float, int], None] | None = None) -> SimulationResult:
    """
    Generate the scenario, run it to the end and record the observed area.

    :param config: scenario (its seed seeds both SUMO and the driver draws)
    :param work_dir: folder for the SUMO files (a temporary folder if None)
    :param progress: called about every simulated minute with (simulated s, vehicles in net)
    :return: the recorded result; rows sorted by (vehicle_id, frame)
    """
    with tempfile.TemporaryDirectory(prefix='lc_sumo_') as tmp:
        folder = Path(work_dir) if work_dir is not None else Path(tmp)
        files = build_scenario(config, folder)
        started = time.perf_counter()
        libsumo.start([find_sumo_binary('sumo'), '-c', str(files.sumocfg)])
        try:
            columns, n_departed = _record(config, progress)
        finally:
            libsumo.close()
        wall = time.perf_counter() - started
    lengths = dict(zip(files.ground_truth['vehicle_id'].tolist(),
                       files.ground_truth['length_m'].tolist()))
    widths = dict(zip(files.ground_truth['vehicle_id'].tolist(),
                      files.ground_truth['width_m'].tolist()))
    vid, frame, x, d, v, a, lane = columns
    length = np.array([lengths[i] for i in vid.tolist()], dtype=np.float64)
    width = np.array([widths[i] for i in vid.tolist()], dtype=np.float64)
    s = x - config.observed_start_x
    order = np.lexsort((frame, vid))
    vid, frame, s, d, v, a, lane, length, width = (
        c[order] for c in (vid, frame, s, d, v, a, lane, length, width))
    t = frame * FRAME_PERIOD_S
    if 'wander_sd_m' in files.ground_truth:
        d, lane = add_lane_wander(vid, d, lane, files.ground_truth,
                                  np.random.default_rng([config.seed, WANDER_STREAM]),
                                  config.lane_width_m)
    traj = Trajectories(vehicle_id=vid, frame=frame, time_s=t, s=s, d=d, v=v, a=a, length=length,
                        width=width, lane=lane, vd=_lateral_speed(vid, t, d))
    return SimulationResult(trajectories=traj, ground_truth=files.ground_truth, config=config,
                            wall_time_s=wall, n_departed=n_departed)


def add_lane_wander(vehicle_id: np.ndarray, d: np.ndarray, lane: np.ndarray,
                    drivers: dict[str, np.ndarray], rng: np.random.Generator,
                    lane_width_m: float = LANE_WIDTH_M) -> tuple[np.ndarray, np.ndarray]:
    """
    Add each driver's in-lane wander to recorded lateral positions.

    The wander is white noise smoothed by a Gaussian kernel of sd ``wander_tau_s / 2`` and
    scaled to the stationary sd ``wander_sd_m`` of the driver: a smooth weave (its lateral speed
    has an sd of about ``sqrt(2) wander_sd_m / wander_tau_s``), unlike a first-order process
    whose 0.1 s steps are rough (a fade-out during changes was tried too: it doubled the lateral
    speed there). It is clipped to +-``WANDER_MAX_M`` and goes on through lane changes, which
    therefore cross the marking a little earlier or later than in SUMO: the lane becomes the
    one that contains the new d (SUMO's lane or, near the marking, its neighbour). SUMO never
    sees the wander (its lcSigma does the same inside SUMO but blocks the merge, see
    ``ScenarioConfig.lc_sigma_median``).

    :param vehicle_id: rows sorted by (vehicle_id, frame), consecutive frames
    :param d: lateral positions, m
    :param lane: NGSIM lane numbers of the rows
    :param drivers: ground truth with ``vehicle_id``, ``wander_sd_m`` and ``wander_tau_s``
    :param rng: the seeded generator of the wander
    :param lane_width_m: lane width, m
    :return: the new d and lane
    """
    row = {int(v): i for i, v in enumerate(drivers['vehicle_id'].tolist())}
    wander = np.zeros_like(d)
    for start, stop in _runs(vehicle_id):
        i = row[int(vehicle_id[start])]
        sigma = 0.5 * float(drivers['wander_tau_s'][i]) / FRAME_PERIOD_S  # in frames
        half = int(math.ceil(3.0 * sigma))
        kernel = np.exp(-0.5 * (np.arange(-half, half + 1) / sigma) ** 2)
        kernel /= math.sqrt(float(np.sum(kernel * kernel)))  # unit stationary sd
        noise = rng.standard_normal(stop - start + 2 * half)
        wander[start:stop] = float(drivers['wander_sd_m'][i]) * np.convolve(
            noise, kernel, mode='valid')
    d = d + np.clip(wander, -WANDER_MAX_M, WANDER_MAX_M)
    new_lane = np.clip(np.floor(d / lane_width_m).astype(np.int64) + 1, lane - 1, lane + 1)
    return d, new_lane


def _record(config: ScenarioConfig, progress: Callable[[float, int], None] | None
            ) -> tuple[tuple[np.ndarray, ...], int]:
    """Step the running simulation to its end and collect the observed rows."""
    geometry = _lane_geometry(config)
    x_lo = config.observed_start_x
    x_hi = x_lo + config.observed_m
    rows: list[tuple] = []
    n_departed = 0
    next_report = 60.0
    end = libsumo.simulation.getEndTime()
    while True:
        libsumo.simulationStep()
        now = libsumo.simulation.getTime()
        frame = int(round(now / FRAME_PERIOD_S))
        for vehicle in libsumo.simulation.getDepartedIDList():
            libsumo.vehicle.subscribe(vehicle, _SUBSCRIBED)
            n_departed += 1
        for vehicle, values in libsumo.vehicle.getAllSubscriptionResults().items():
            lane_id = values[tc.VAR_LANE_ID]
            if lane_id not in geometry:  # '' while teleporting, or a junction's internal lane
                continue
            x_start, d_centre, lane = geometry[lane_id]
            x = x_start + values[tc.VAR_LANEPOSITION]
            if x < x_lo or x > x_hi or lane_id.startswith(RAMP_EDGE):
                continue
            rows.append((int(vehicle), frame, x, d_centre - values[tc.VAR_LANEPOSITION_LAT],
                         values[tc.VAR_SPEED], values[tc.VAR_ACCELERATION], lane))
        if progress is not None and now >= next_report:
            progress(now, libsumo.vehicle.getIDCount())
            next_report += 60.0
        if now >= end - 0.5 * FRAME_PERIOD_S or (
                libsumo.simulation.getMinExpectedNumber() == 0 and now > 1.0):
            break
    if rows:
        cols = list(zip(*rows))
    else:
        cols = [()] * 7
    dtypes = (np.int64, np.int64) + (np.float64,) * 4 + (np.int64,)
    return tuple(np.asarray(c, dtype=dt) for c, dt in zip(cols, dtypes)), n_departed


def lane_change_counts(traj: Trajectories) -> dict[str, int]:
    """
    Count lane changes in recorded trajectories, NGSIM style.

    A change is a step where a vehicle's lane number differs from its previous recorded frame.
    7 -> 6 is an on-ramp merge and counted apart; otherwise a lower lane number is a change to the
    left, a higher one a change to the right (6 -> 7 included, as in the real event list).

    :param traj: trajectories sorted by (vehicle_id, frame)
    :return: counts ``left``, ``right``, ``merge`` and ``vehicles``
    """
    same = np.diff(traj.vehicle_id) == 0
    prev = traj.lane[:-1][same]
    new = traj.lane[1:][same]
    changed = (prev != new) & (prev > 0) & (new > 0)
    prev, new = prev[changed], new[changed]
    merge = (prev == RAMP_LANE) & (new == RAMP_LANE - 1)
    return {'left': int(np.sum((new < prev) & ~merge)), 'right': int(np.sum(new > prev)),
            'merge': int(np.sum(merge)), 'vehicles': int(np.unique(traj.vehicle_id).size)}


@dataclass
class LateralStatistics:
    """
    Human-likeness figures of lateral motion, comparable between simulated and real traffic.

    Durations are per lane change (events of ``labels.lane_change_events``, merges excluded):
    from the last frame within ``LATERAL_BAND_M`` of the old lane centre before the event to
    the first frame within it of the new lane centre. Changes whose start or end is not
    recorded are counted in ``truncated`` and left out of the durations and peaks.
    """

    durations_s: np.ndarray  # one per complete lane change
    peak_lateral_speed_mps: np.ndarray  # max |vd| during each complete change
    offset_sd_m: np.ndarray  # per vehicle: sd of (d - lane centre) while keeping its lane
    offset_m: np.ndarray  # every lane-keeping row: d - lane centre
    left: int
    right: int
    truncated: int
    vehicles: int
    vehicle_hours: float
    vehicle_km: float

    _ARRAYS = ('durations_s', 'peak_lateral_speed_mps', 'offset_sd_m', 'offset_m')

    @classmethod
    def combine(cls, parts: list[LateralStatistics]) -> LateralStatistics:
        """Pool the statistics of several recordings or runs."""
        return cls(**{
            name: np.concatenate([getattr(p, name) for p in parts]) if name in cls._ARRAYS
            else sum(getattr(p, name) for p in parts)
            for name in (f.name for f in fields(cls))})

    def summary(self) -> dict[str, float]:
        """Return the compared figures (medians and spreads) as one flat dict."""
        def quantile(values: np.ndarray, q: float) -> float:
            return float(np.quantile(values, q)) if values.size else float('nan')

        changes = self.left + self.right
        return {
            'lane_changes': changes, 'complete_changes': int(self.durations_s.size),
            'duration_p10_s': quantile(self.durations_s, 0.1),
            'duration_median_s': quantile(self.durations_s, 0.5),
            'duration_p90_s': quantile(self.durations_s, 0.9),
            'peak_vd_median_mps': quantile(self.peak_lateral_speed_mps, 0.5),
            'peak_vd_p90_mps': quantile(self.peak_lateral_speed_mps, 0.9),
            'offset_sd_median_m': quantile(self.offset_sd_m, 0.5),
            'offset_sd_p90_m': quantile(self.offset_sd_m, 0.9),
            'offset_pooled_sd_m': float(np.std(self.offset_m)) if self.offset_m.size
            else float('nan'),
            'left_share': self.left / changes if changes else float('nan'),
            'changes_per_vehicle': changes / self.vehicles if self.vehicles else float('nan'),
            'changes_per_vehicle_hour': changes / self.vehicle_hours if self.vehicle_hours > 0
            else float('nan'),
            'changes_per_vehicle_km': changes / self.vehicle_km if self.vehicle_km > 0
            else float('nan'),
        }


def span_lateral_speed(traj: Trajectories, span_s: float = LATERAL_SPEED_SPAN_S) -> np.ndarray:
    """
    Return the rate of ``d`` over a centred span, per vehicle segment (ends: one-sided).

    The same plain difference is applied to simulated and real tracks, so that their peaks are
    compared alike (a raw tracker position is too noisy for a one-step difference).

    :param traj: rows sorted by (vehicle_id, frame)
    :param span_s: the span of the difference, s
    :return: lateral speed per row, m/s
    """
    half = max(1, int(round(0.5 * span_s / FRAME_PERIOD_S)))
    n = len(traj)
    index = np.arange(n)
    start = np.flatnonzero(segment_starts(traj))
    seg = np.cumsum(segment_starts(traj)) - 1
    first = start[seg]
    last = np.append(start[1:] - 1, n - 1)[seg]
    lo = np.maximum(index - half, first)
    hi = np.minimum(index + half, last)
    dt = traj.time_s[hi] - traj.time_s[lo]
    return np.where(dt > 0, (traj.d[hi] - traj.d[lo]) / np.where(dt > 0, dt, 1.0), 0.0)


def lateral_statistics(traj: Trajectories, *, lane_count: int,
                       lane_width_m: float = LANE_WIDTH_M) -> LateralStatistics:
    """
    Measure lane-change durations, peak lateral speeds and in-lane wander of any trajectories.

    Lane centres are at ``(lane - 0.5) * lane_width_m`` (the frame of every loader). In-lane
    rows are those of a known lane at least ``KEEP_MARGIN_S`` from every lane change or merge
    of their vehicle; a vehicle with at least ``MIN_KEEP_S`` of them gives one offset sd.

    :param traj: trajectories (any order)
    :param lane_count: mainline lanes (lanes above are ramps; changes from them are merges)
    :param lane_width_m: lane width of the road frame
    :return: the statistics
    """
    srt = traj.sorted_by_vehicle()
    events = lane_change_events(srt, lane_count=lane_count)
    row_of = {(int(v), int(f)): i for i, (v, f) in enumerate(zip(srt.vehicle_id.tolist(),
                                                                 srt.frame.tolist()))}
    seg = np.cumsum(segment_starts(srt)) - 1
    vd = span_lateral_speed(srt)
    centre = (srt.lane - 0.5) * lane_width_m
    durations, peaks = [], []
    truncated = 0
    near_change = np.zeros(len(srt), bool)
    margin = int(round(KEEP_MARGIN_S / FRAME_PERIOD_S))
    for k in range(len(events)):
        row = row_of[(int(events.vehicle_id[k]), int(events.frame[k]))]
        same = np.flatnonzero(seg == seg[row])
        near_change[max(same[0], row - margin):min(same[-1], row + margin) + 1] = True
        if events.kind[k] == MERGE:
            continue
        old_centre = (events.from_lane[k] - 0.5) * lane_width_m
        new_centre = (events.to_lane[k] - 0.5) * lane_width_m
        before = np.flatnonzero(
            np.abs(srt.d[same[0]:row] - old_centre) <= LATERAL_BAND_M)
        after = np.flatnonzero(np.abs(srt.d[row:same[-1] + 1] - new_centre) <= LATERAL_BAND_M)
        if before.size == 0 or after.size == 0:
            truncated += 1
            continue
        start, stop = same[0] + before[-1], row + after[0]
        durations.append(srt.time_s[stop] - srt.time_s[start])
        peaks.append(float(np.max(np.abs(vd[start:stop + 1]))))
    keep = ~near_change & (srt.lane != UNKNOWN_LANE) & (srt.lane <= lane_count)
    offset = srt.d - centre
    sds = []
    min_rows = int(round(MIN_KEEP_S / FRAME_PERIOD_S))
    for start, stop in _runs(srt.vehicle_id):
        mask = keep[start:stop]
        if mask.sum() >= min_rows:
            sds.append(float(np.std(offset[start:stop][mask])))
    km, hours = exposure(srt)
    return LateralStatistics(
        durations_s=np.asarray(durations, dtype=np.float64),
        peak_lateral_speed_mps=np.asarray(peaks, dtype=np.float64),
        offset_sd_m=np.asarray(sds, dtype=np.float64), offset_m=offset[keep],
        left=int(np.sum(events.kind == LEFT)), right=int(np.sum(events.kind == RIGHT)),
        truncated=truncated, vehicles=int(np.unique(srt.vehicle_id).size), vehicle_hours=hours,
        vehicle_km=km)


def summarize(result: SimulationResult) -> dict:
    """Return counts and lane-change rates of a run (what summary.json holds)."""
    counts = lane_change_counts(result.trajectories)
    vehicles = max(counts['vehicles'], 1)
    return {
        'seed': result.config.seed, 'minutes': result.config.minutes,
        'wall_time_s': round(result.wall_time_s, 3), 'vehicles_departed': result.n_departed,
        'vehicles_recorded': counts['vehicles'], 'rows': len(result.trajectories),
        'lane_changes_left': counts['left'], 'lane_changes_right': counts['right'],
        'merges': counts['merge'],
        'left_per_vehicle': round(counts['left'] / vehicles, 4),
        'right_per_vehicle': round(counts['right'] / vehicles, 4),
        'left_right_ratio': round(counts['left'] / max(counts['right'], 1), 3),
        'mean_speed_mps': round(float(np.mean(result.trajectories.v)), 3)
        if len(result.trajectories) else 0.0,
    }


def export(result: SimulationResult, out_dir: Path) -> dict[str, Path]:
    """
    Write trajectories.txt (NGSIM), ground_truth.csv and summary.json into ``out_dir``.

    The summary leaves out the wall time so that the same seed gives byte-identical files.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {'trajectories': out_dir / 'trajectories.txt',
             'ground_truth': out_dir / 'ground_truth.csv', 'summary': out_dir / 'summary.json'}
    ngsim.write_txt(result.trajectories, paths['trajectories'])
    write_ground_truth_csv(result.ground_truth, paths['ground_truth'],
                           np.unique(result.trajectories.vehicle_id))
    summary = summarize(result)
    summary.pop('wall_time_s')
    paths['summary'].write_text(json.dumps(summary, indent=2, sort_keys=True) + '\n')
    return paths


def main(argv: list[str] | None = None) -> int:
    """Run the simulation and export it (CLI)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--minutes', type=float, default=10.0, help='demand duration')
    parser.add_argument('--seed', type=int, default=1)
    parser.add_argument('--exit-lanes', type=int, default=6,
                        help='lanes after the observed area; 4 = a lane-drop bottleneck with '
                             'stop-and-go traffic (default 6: free flow to near capacity)')
    parser.add_argument('--lateral-model', choices=('lc2013', 'sublane'), default='lc2013',
                        help='sublane: SL2015 with per-driver lateral motion, in-lane wander and '
                             'eagerness (about 4x slower; see tools/lateral_stats.py)')
    parser.add_argument('--out', type=Path, required=True, help='output folder')
    parser.add_argument('--work-dir', type=Path, default=None,
                        help='keep the generated SUMO files here (default: a temp folder)')
    args = parser.parse_args(argv)
    config = ScenarioConfig(minutes=args.minutes, seed=args.seed, exit_lanes=args.exit_lanes,
                            lateral_model=args.lateral_model)

    def report(now: float, count: int) -> None:
        print(f'  simulated {now / 60.0:5.1f} min, {count} vehicles in the network', flush=True)

    print(f'SUMO run: {args.minutes:g} min, seed {args.seed}', flush=True)
    result = simulate(config, args.work_dir, report)
    paths = export(result, args.out)
    summary = summarize(result)
    print(json.dumps(summary, indent=2))
    for name, path in paths.items():
        print(f'{name}: {path}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
