"""
Import the NGSIM US-101 CommonRoad scenarios as road-aligned ``Trajectories``.

The scenarios (``../shared/commonroad`` and ``../shared/acceptance``, see their READMEs) give
global x, y (m), orientation, speed and acceleration of every car at 0.1 s steps, and a lanelet
network. They are already in SI units; this module only changes the frame:

- Lanes: lanelets are merged along their successors into lanes, which are ordered across the
  road from the left with the lanelets' same-direction left/right adjacency, so lane 1 is the
  leftmost. A lanelet that continues into its successor therefore never changes the lane index.
  The projection is :class:`lc_predictor.road.RoadProjection` (the one the map-frame input uses).
- s: arc length along the leftmost lane's centreline of the foot of the front bumper,
  ``position + (length / 2) * (cos(theta), sin(theta))`` (the same s for all lanes; the line is
  extended straight beyond its ends, the normal interpolated across its vertices).
- Lane and d: the centre of the car lies in the lane k between whose left and right bounds it
  is; with ``f = o_left / (o_left - o_right)`` its fraction of the lane's local width (o = signed
  distance from a bound along the s line's normal, positive to the right),
  ``d = (k - 1 + f) * LANE_WIDTH_M``. On a lane
  exactly LANE_WIDTH_M wide this is ``d = (k - 0.5) * W + offset from the centreline``; on the
  real lanes (2.9 to 4.2 m) the offset is scaled by ``W / width``, which keeps d continuous at
  the markings (no jumps in vd) and ``lane == floor(d / W) + 1`` inside the road.
- v, a: the reported speed and acceleration times ``cos(theta - lane heading)`` (kept as
  ``v_raw``/``a_raw``). By default s and d are then smoothed and v, a, vd re-derived with
  ``smoothing.smooth_kinematics``, as for NGSIM; the lane stays the one of the raw position.
  Without smoothing, vd is the central difference of d.

Each recording ``USA_US101-<recording>_<variant>_<T|S>-1.xml`` comes as several variants that
share most vehicles (each removes one for its planning problem; ``S`` files only give initial
states). Vehicles are matched across the variants of a recording by identical trajectories, not
by obstacle id (variant 5 of recording 3 reuses ids for different trajectories), and the longest
copy is kept, so every real vehicle appears once. Vehicle ids are
``recording * 100000 + reuse * 10000 + obstacle_id``, ``reuse`` counting earlier different
trajectories with the same obstacle id in that recording (normally 0); they are unique across
the dev and acceptance sets, whose recording numbers differ. The recording's part of an id comes
from :func:`vehicle_id_base` (site 0); other importers (the urban arterials, whose recording
numbers repeat between maps) take their own sites there, so no two maps share an id.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
import json
from pathlib import Path
import re
import shutil
import tarfile

from commonroad.common.file_reader import CommonRoadFileReader
from commonroad.prediction.prediction import TrajectoryPrediction
from commonroad.scenario.lanelet import LaneletNetwork
from lc_predictor.road.lane_map import LaneMap
from lc_predictor.road.projection import RoadProjection
from lc_predictor.shared_data import cache_dir, shared_file
from lc_predictor.traffic.causal_kinematics import apply_input_mode
from lc_predictor.traffic.smoothing import smooth_kinematics
from lc_predictor.traffic.trajectories import FRAME_PERIOD_S, Trajectories
import numpy as np

DEV_TARBALL = ('commonroad', 'commonroad_us101_dev.tar.xz')
ACCEPTANCE_TARBALL = ('acceptance', 'commonroad_us101_acceptance.tar.xz')

RECORDING_ID_FACTOR = 100_000
REUSE_ID_FACTOR = 10_000
SITE_ID_FACTOR = 1_000  # recording numbers per site in the vehicle ids (see vehicle_id_base)
MATCH_TOLERANCE_M = 1e-3  # two copies of a vehicle agree to the file's 4 decimals

_CACHE_VERSION = 7  # 7: lane headings smoothed (speed along the lane); 6: smoothed reference
_FILE_NAME = re.compile(
    r'^(?P<recording>.+-(?P<number>\d+))_(?P<variant>\d+)_(?P<kind>[A-Z])-\d+\.xml$')


@dataclass
class Recording:
    """All unique vehicles of one recording, merged over its scenario variants."""

    name: str  # e.g. 'USA_US101-3'
    trajectories: Trajectories
    lane_count: int
    source_files: tuple[str, ...]  # file names of the variants that were merged


@dataclass
class _Vehicle:
    """The raw states of one obstacle of one file."""

    obstacle_id: int
    frame: np.ndarray
    xy: np.ndarray  # centre of the rectangle
    orientation: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    length: float
    width: float


class RoadFrame:
    """The lanes of a lanelet network ordered from the left, and the (s, d, lane) projection."""

    def __init__(self, projection: RoadProjection) -> None:
        """Wrap the curvilinear projection of a lane map (:mod:`lc_predictor.road`)."""
        self.projection = projection

    @property
    def lane_count(self) -> int:
        """Return the number of lanes."""
        return self.projection.lane_count

    @classmethod
    def from_lanelet_network(cls, network: LaneletNetwork) -> RoadFrame:
        """
        Merge lanelets along successors into lanes and order them by adjacency.

        :param network: the lanelets of one carriageway
        :return: the road frame
        :raises ValueError: if the lanes do not form one road across (see ``RoadProjection``)
        """
        return cls(RoadProjection(LaneMap.from_lanelet_network(network)))

    def project(self, centre_xy: np.ndarray, front_xy: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """
        Project vehicle positions onto the road.

        :param centre_xy: (n, 2) centres, which give lane and d
        :param front_xy: (n, 2) front-bumper midpoints, which give s
        :return: s (m), d (m), lane (1 = leftmost) and the lane heading (rad), each (n,)
        """
        return self.projection.project(centre_xy, front_xy)


def _read_vehicles(path: Path) -> tuple[list[_Vehicle], LaneletNetwork]:
    """Read the dynamic obstacles and the lanelet network of one scenario file."""
    scenario, _ = CommonRoadFileReader(str(path)).open()
    if abs(scenario.dt - FRAME_PERIOD_S) > 1e-9:
        raise ValueError(f'{path.name}: time step {scenario.dt} s, expected {FRAME_PERIOD_S} s')
    vehicles = []
    for obstacle in scenario.dynamic_obstacles:
        states = [obstacle.initial_state]
        if isinstance(obstacle.prediction, TrajectoryPrediction):
            states += list(obstacle.prediction.trajectory.state_list)
        shape = obstacle.obstacle_shape
        orientation = np.array([st.orientation for st in states], dtype=np.float64)
        shift = getattr(shape, 'origin_x_shift', 0.0) or 0.0
        xy = np.array([st.position for st in states], dtype=np.float64)
        xy -= shift * np.column_stack((np.cos(orientation), np.sin(orientation)))
        vehicles.append(_Vehicle(
            obstacle_id=int(obstacle.obstacle_id),
            frame=np.array([st.time_step for st in states], dtype=np.int64),
            xy=xy,
            orientation=orientation,
            velocity=np.array([_value(st, 'velocity') for st in states]),
            acceleration=np.array([_value(st, 'acceleration') for st in states]),
            length=float(shape.length),
            width=float(shape.width)))
    return vehicles, scenario.lanelet_network


def _value(state: object, name: str) -> float:
    """Return a state attribute as a float, NaN when the state does not have it."""
    value = getattr(state, name, None)
    return float('nan') if value is None else float(value)


def _same_vehicle(a: _Vehicle, b: _Vehicle) -> bool:
    """Return whether two obstacles are copies of one vehicle (same shape and path)."""
    if abs(a.length - b.length) > MATCH_TOLERANCE_M or abs(a.width - b.width) > MATCH_TOLERANCE_M:
        return False
    common, ia, ib = np.intersect1d(a.frame, b.frame, return_indices=True)
    if common.size == 0:
        return False
    return bool(np.all(np.abs(a.xy[ia] - b.xy[ib]) <= MATCH_TOLERANCE_M))


def _merge_variants(variants: list[list[_Vehicle]]) -> list[tuple[int, _Vehicle]]:
    """Keep one copy (the longest) of every vehicle; return (reuse, vehicle) pairs."""
    unique: list[_Vehicle] = []
    for vehicles in variants:
        for vehicle in vehicles:
            for i, kept in enumerate(unique):
                if _same_vehicle(kept, vehicle):
                    if vehicle.frame.size > kept.frame.size:
                        unique[i] = vehicle
                    break
            else:
                unique.append(vehicle)
    seen: dict[int, int] = {}
    out = []
    for vehicle in unique:
        reuse = seen.get(vehicle.obstacle_id, 0)
        seen[vehicle.obstacle_id] = reuse + 1
        out.append((reuse, vehicle))
    return out


def _lateral_speed(vehicle_id: np.ndarray, time_s: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Differentiate d per vehicle (central differences inside, one-sided at the ends)."""
    vd = np.zeros_like(d)
    order = np.lexsort((time_s, vehicle_id))
    ids = vehicle_id[order]
    bounds = np.flatnonzero(np.diff(ids)) + 1
    for rows in np.split(order, bounds):
        if rows.size >= 2:
            vd[rows] = np.gradient(d[rows], time_s[rows])
    return vd


def vehicle_id_base(number: int, site: int = 0) -> int:
    """
    Return the first vehicle id of recording ``number`` of ``site``: one id scheme for all maps.

    Ids are ``(site * SITE_ID_FACTOR + number) * RECORDING_ID_FACTOR + k`` with
    ``0 <= k < RECORDING_ID_FACTOR`` per vehicle (or track). Site 0 is US-101 (its ids are
    ``number * RECORDING_ID_FACTOR + k``); maps whose recording numbers repeat (Lankershim-1,
    Peachtree-1) take different sites, so their vehicles never share an id.

    :raises ValueError: if the number or site does not fit the scheme
    """
    if not 0 <= number < SITE_ID_FACTOR or site < 0:
        raise ValueError(f'recording {number} of site {site} does not fit the id scheme')
    return (site * SITE_ID_FACTOR + number) * RECORDING_ID_FACTOR


def check_unique_vehicle_ids(recordings: list[Recording]) -> None:
    """
    Raise if two recordings share a vehicle id (the pipeline would join their vehicles).

    :raises ValueError: naming the first shared id and both recordings
    """
    owner: dict[int, str] = {}
    for rec in recordings:
        for vid in np.unique(rec.trajectories.vehicle_id).tolist():
            if vid in owner:
                raise ValueError(f'vehicle id {vid} is in both {owner[vid]} and {rec.name}: '
                                 'vehicle ids would clash')
            owner[vid] = rec.name


def along_lane(velocity: np.ndarray, acceleration: np.ndarray, cos_rel: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
    """
    Return speed and acceleration along the lane (the reported ones times ``cos_rel``).

    A missing acceleration (NaN) becomes the rate of that speed when there are two rows or more.

    :param velocity: (n,) reported speeds (m/s)
    :param acceleration: (n,) reported accelerations (m/s^2), NaN where missing
    :param cos_rel: (n,) cosine of the heading relative to the lane
    """
    speed = velocity * cos_rel
    accel = acceleration * cos_rel
    if np.isnan(accel).any() and speed.size >= 2:
        accel = np.where(np.isnan(accel), np.gradient(speed, FRAME_PERIOD_S), accel)
    return speed, accel


def vehicle_columns(vehicle_id: int, frame: np.ndarray, s: np.ndarray, d: np.ndarray,
                    v: np.ndarray, a: np.ndarray, length: float, width: float,
                    lane: np.ndarray) -> dict[str, np.ndarray]:
    """Return the rows of one vehicle (or track) as the columns ``trajectories_from`` joins."""
    n = frame.size
    return {'vehicle_id': np.full(n, vehicle_id), 'frame': frame, 's': s, 'd': d, 'v': v,
            'a': a, 'length': np.full(n, length), 'width': np.full(n, width), 'lane': lane}


def trajectories_from(parts: list[dict[str, np.ndarray]]) -> Trajectories:
    """
    Join per-vehicle columns (:func:`vehicle_columns`) into a table sorted by vehicle.

    The time is ``frame * FRAME_PERIOD_S`` and vd the central difference of d per vehicle.
    """
    table = {name: np.concatenate([part[name] for part in parts]) for name in parts[0]}
    time_s = table['frame'] * FRAME_PERIOD_S
    vd = _lateral_speed(table['vehicle_id'], time_s, table['d'])
    return Trajectories(time_s=time_s, vd=vd, **table).sorted_by_vehicle()


def _build(number: int, pairs: list[tuple[int, _Vehicle]], road: RoadFrame) -> Trajectories:
    """Project the unique vehicles of one recording into a ``Trajectories`` table."""
    parts = []
    for reuse, veh in pairs:
        if veh.obstacle_id >= REUSE_ID_FACTOR:
            raise ValueError(f'obstacle id {veh.obstacle_id} does not fit the id scheme')
        heading = np.column_stack((np.cos(veh.orientation), np.sin(veh.orientation)))
        s, d, lane, lane_heading = road.project(veh.xy, veh.xy + 0.5 * veh.length * heading)
        speed, accel = along_lane(veh.velocity, veh.acceleration,
                                  np.cos(veh.orientation - lane_heading))
        vid = vehicle_id_base(number) + reuse * REUSE_ID_FACTOR + veh.obstacle_id
        parts.append(vehicle_columns(vid, veh.frame, s, d, speed, accel, veh.length, veh.width,
                                     lane))
    return trajectories_from(parts)


def _scenario_files(paths_or_folder: str | Path | list[str | Path]) -> list[Path]:
    """Expand a folder (all its ``*.xml``) or a list of files and folders."""
    items = [paths_or_folder] if isinstance(paths_or_folder, (str, Path)) else paths_or_folder
    files: list[Path] = []
    for item in items:
        path = Path(item)
        files.extend(sorted(path.glob('*.xml')) if path.is_dir() else [path])
    return files


def import_recordings(paths_or_folder: str | Path | list[str | Path], *,
                      smooth: bool = True, input_mode: str | None = None) -> list[Recording]:
    """
    Read CommonRoad scenario files and return one de-duplicated ``Recording`` per recording.

    :param paths_or_folder: a folder of scenario files, one file, or a list of files/folders;
        names must follow ``<map>-<recording>_<variant>_<kind>-<n>.xml``
    :param smooth: smooth s and d and re-derive v, a, vd (:func:`smooth_kinematics`); else v
        and a are the reported ones and vd is the central difference of d
    :param input_mode: when given, replaces ``smooth``: ``'tracker'`` (raw positions, causal
        lateral speed) or ``'as-recorded'`` (smoothed), see
        :func:`lc_predictor.traffic.causal_kinematics.apply_input_mode`
    :return: recordings sorted by recording number
    :raises ValueError: on an unexpected file name, time step, lanelet network or id clash
    """
    groups: dict[tuple[int, str], list[tuple[int, str, Path]]] = {}
    for path in _scenario_files(paths_or_folder):
        match = _FILE_NAME.match(path.name)
        if match is None:
            raise ValueError(f'unexpected scenario file name: {path.name}')
        key = (int(match['number']), match['recording'])
        groups.setdefault(key, []).append((int(match['variant']), match['kind'], path))
    numbers = [number for number, _ in groups]
    if len(set(numbers)) != len(numbers):
        raise ValueError('two maps share a recording number: vehicle ids would clash')
    recordings = []
    for (number, name), files in sorted(groups.items()):
        # trajectory files ('T') before initial-state-only files ('S') of the same variant
        files.sort(key=lambda item: (item[0], item[1] != 'T', item[2].name))
        variants = []
        road = None
        for _, _, path in files:
            vehicles, network = _read_vehicles(path)
            variants.append(vehicles)
            if road is None:  # the variants of a recording share their lanelet network
                road = RoadFrame.from_lanelet_network(network)
        trajectories = _build(number, _merge_variants(variants), road)
        if input_mode is not None:
            trajectories = apply_input_mode(trajectories, input_mode)
        elif smooth:
            trajectories = smooth_kinematics(trajectories)
        recordings.append(Recording(name=name, trajectories=trajectories,
                                    lane_count=road.lane_count,
                                    source_files=tuple(path.name for _, _, path in files)))
    return recordings


def _stamp(tarball: Path) -> str:
    """Return the size and modification time that identify a tarball's version."""
    stat = tarball.stat()
    return f'{stat.st_size}_{stat.st_mtime_ns}'


def unpack(tarball: str | Path) -> Path:
    """
    Unpack a scenario tarball into the cache once; return the folder with the files.

    :param tarball: path of a ``*.tar.xz`` whose members sit in one top-level folder
    :return: the unpacked top-level folder inside ``cache_dir('commonroad', ...)``
    """
    tarball = Path(tarball)
    stem = tarball.name.split('.')[0]
    root = cache_dir('commonroad', 'unpacked')
    target = root / stem
    marker = root / f'{stem}.stamp'
    stamp = _stamp(tarball)
    if target.is_dir() and marker.is_file() and marker.read_text() == stamp:
        return target
    staging = root / f'{stem}.partial'
    shutil.rmtree(staging, ignore_errors=True)
    with tarfile.open(tarball) as archive:
        archive.extractall(staging, filter='data')
    inner = [p for p in staging.iterdir() if p.is_dir()]
    source = inner[0] if len(inner) == 1 and not any(staging.glob('*.xml')) else staging
    shutil.rmtree(target, ignore_errors=True)
    source.rename(target)
    shutil.rmtree(staging, ignore_errors=True)
    marker.write_text(stamp)
    return target


def _save(path: Path, recordings: list[Recording]) -> None:
    """Write recordings to one ``.npz`` (columns) with a JSON header."""
    arrays = {}
    header = []
    for i, rec in enumerate(recordings):
        header.append({'name': rec.name, 'lane_count': rec.lane_count,
                       'source_files': list(rec.source_files)})
        for column in Trajectories.column_names():
            arrays[f'{i}/{column}'] = getattr(rec.trajectories, column)
    partial = path.with_suffix('.partial.npz')
    np.savez(partial, header=np.array(json.dumps(header)), **arrays)
    partial.rename(path)


def _load(path: Path) -> list[Recording]:
    """Read recordings written by ``_save``."""
    with np.load(path, allow_pickle=False) as data:
        header = json.loads(str(data['header']))
        columns = Trajectories.column_names()
        return [Recording(
            name=item['name'],
            trajectories=Trajectories(**{c: data[f'{i}/{c}'] for c in columns}),
            lane_count=int(item['lane_count']),
            source_files=tuple(item['source_files'])) for i, item in enumerate(header)]


def import_cache_path(tarballs: Sequence[Path], tag: str = '') -> Path:
    """
    Return the cache file of an import of the tarballs.

    Its name holds the tarballs' names, sizes and mtimes, the caller's ``tag`` (its own
    version) and these readers' ``_CACHE_VERSION``, so any of them changing rebuilds it.
    """
    key = '+'.join(f'{t.name.split(".")[0]}_{_stamp(t)}' for t in tarballs)
    return cache_dir('commonroad') / f'{key}{tag}_v{_CACHE_VERSION}.npz'


def cached_import(path: Path, build: Callable[[], list[Recording]]) -> list[Recording]:
    """
    Return the recordings cached at ``path``, or build and cache them (the key is the caller's).

    :param path: ``.npz`` cache file; its name must change whenever ``build`` would give others
    :param build: the (slow) import, run only when the file is absent
    """
    if path.is_file():
        return _load(path)
    recordings = build()
    _save(path, recordings)
    return recordings


def load_tarball(tarball: str | Path, *, smooth: bool = True,
                 input_mode: str | None = None) -> list[Recording]:
    """
    Unpack and import a scenario tarball, cached as ``.npz`` keyed by its size and mtime.

    The cache holds the unsmoothed import; smoothing (fast) or, when ``input_mode`` is given
    (it replaces ``smooth``, see :func:`import_recordings`), the input mode is applied on every
    load.
    """
    tarball = Path(tarball)
    recordings = cached_import(import_cache_path([tarball]),
                               lambda: import_recordings(unpack(tarball), smooth=False))
    for rec in recordings:
        if input_mode is not None:
            rec.trajectories = apply_input_mode(rec.trajectories, input_mode)
        elif smooth:
            rec.trajectories = smooth_kinematics(rec.trajectories)
    return recordings


def load_dev_set(*, smooth: bool = True, input_mode: str | None = None) -> list[Recording]:
    """Return the recordings of ``../shared/commonroad/commonroad_us101_dev.tar.xz``."""
    return load_tarball(shared_file(*DEV_TARBALL), smooth=smooth, input_mode=input_mode)


def load_acceptance_set(*, smooth: bool = True,
                        input_mode: str | None = None) -> list[Recording]:
    """Return the acceptance recordings: for final figures only, never for tuning."""
    return load_tarball(shared_file(*ACCEPTANCE_TARBALL), smooth=smooth, input_mode=input_mode)
