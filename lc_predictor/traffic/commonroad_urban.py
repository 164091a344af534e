"""
Import CommonRoad scenarios with branching lanelet networks (NGSIM urban arterials) per lanelet.

Lankershim and Peachtree (``../shared/commonroad``, see its README) have intersections, turning
lanelets and both driving directions, so one road frame over a whole file does not exist and
:mod:`lc_predictor.traffic.commonroad_import` refuses them. Here every position is taken
relative to the lanelet it is on, and the network is cut into *sections* in which the pipeline's
road frame (s, d, lane from the left) holds:

- Pieces and sections: lanelets are joined along one-to-one successor links into lane pieces
  (:meth:`lc_predictor.road.lane_map.LaneMap.pieces`), pieces linked by same-direction left/right
  adjacency form a section (one driving direction of a road stretch between branches). A
  section's lanes are its pieces' columns from the left (lane 1 = leftmost), its lane count their
  number; left/right lane existence therefore comes from the adjacency. Sections with one lane
  (turning lanelets, most intersection lanelets) are left out: nobody changes lanes there.
- The lanelet of a row: of the lanelets that hold the vehicle's centre and run within
  ``MAX_HEADING_DIFF_RAD`` of its orientation, the one of the row before if it still holds it,
  else the one whose centre line is nearest.
- s, d, lane: s is the arc length of the front bumper along the section's reference line (the
  centre line of its longest piece, extended straight); with ``f`` the centre's fraction of its
  lanelet's width from the left bound, ``d = (column + f) * LANE_WIDTH_M`` and
  ``lane = column + 1``: the offset from the lanelet's centre line scaled by
  ``LANE_WIDTH_M / width``, continuous across a marking into the adjacent lanelet, as in the
  US-101 import.
- Tracks: a vehicle's rows are cut where it leaves a section, where frames are missing and where
  its column changes without a move to the left/right adjacent lanelet (of its lanelet or of
  that lanelet's successor or predecessor): so a lane change of
  :func:`lc_predictor.traffic.labels.lane_change_events` is a move to an adjacent lanelet,
  never a move to a successor. Every track is a vehicle of
  the pipeline (history restarting at a cut).
- Vehicle ids: ``commonroad_import.vehicle_id_base(recording, site) + track`` (track = 1, 2, ...
  in the recording), with the map's site from ``URBAN_SITES``: Lankershim and Peachtree both
  have recordings 1 and 2, so without the site their tracks would share ids. :func:`load_urban`
  checks over both archives that no id is in two recordings
  (``commonroad_import.check_unique_vehicle_ids``).

v and a are the reported speed and acceleration times ``cos(orientation - lanelet heading)``,
vd the central difference of d, as in the US-101 import; the input mode is applied on load.
One :class:`lc_predictor.traffic.commonroad_import.Recording` per (recording, section), named
``<recording>#<section>``, so that the neighbourhood and label code run on each with its lane
count. Variants of a recording are merged like the US-101 ones. The import is cached under its
own ``_CACHE_VERSION`` (bump it when this module changes what is imported) and that of the
``commonroad_import`` readers it uses, as the US-101 union is.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
import re

from lc_predictor.road.lane_map import _resample, LaneMap
from lc_predictor.road.projection import Polyline
from lc_predictor.shared_data import shared_file
from lc_predictor.traffic import commonroad_import as cri
from lc_predictor.traffic.causal_kinematics import apply_input_mode
from lc_predictor.traffic.trajectories import LANE_WIDTH_M
import numpy as np

URBAN_TARBALLS = (('commonroad', 'commonroad_ngsim_lankershim_dev.tar.xz'),
                  ('commonroad', 'commonroad_ngsim_peachtree_dev.tar.xz'))
URBAN_SITES = {'USA_Lanker': 1, 'USA_Peach': 2}  # id site of each map (US-101 is site 0)
MAX_HEADING_DIFF_RAD = np.pi / 3  # a lanelet more than 60 deg off the car's heading is not its
END_TOLERANCE_M = 0.5  # a lanelet holds points this far beyond its ends (joints between lanelets)
_BELOW_ONE = 1.0 - 1e-9  # keeps a car on a marking inside its lane: floor(d / W) + 1 == lane
_CACHE_VERSION = 2  # 2: ids unique across the maps (site in the id); own key, not US-101's


@dataclass(frozen=True)
class _LaneletShape:
    """One lanelet: centre line, width along it, bounding box, piece and section."""

    lanelet_id: int
    centre: Polyline
    width_arc: np.ndarray  # arc length of the centre vertices (m)
    width: np.ndarray  # lanelet width at those vertices (m)
    box: np.ndarray  # (4,) x_min, y_min, x_max, y_max
    section: int
    column: int  # 0 = leftmost of its section


@dataclass(frozen=True)
class Section:
    """Pieces linked by same-direction adjacency: a one-way road stretch between branches."""

    index: int
    lane_count: int
    reference: Polyline  # s is measured along it
    lanelet_ids: tuple[int, ...]


class UrbanRoads:
    """The sections of a (branching) lanelet network and the per-lanelet projection."""

    def __init__(self, lane_map: LaneMap) -> None:
        """
        Cut the lane map into sections (see the module docstring).

        :param lane_map: all lanelets of a file (both directions, intersections)
        :raises LaneMapError: if neighbours disagree on the order across the road
        """
        pieces = lane_map.pieces()
        piece_of = {lid: i for i, p in enumerate(pieces) for lid in p.lane_ids}
        parent = list(range(len(pieces)))

        def root(i: int) -> int:
            while parent[i] != i:
                parent[i] = parent[parent[i]]
                i = parent[i]
            return i

        for lane in lane_map.lanes:
            for other in (lane.left_neighbour, lane.right_neighbour):
                if other is not None:
                    parent[root(piece_of[lane.lane_id])] = root(piece_of[other])
        groups: dict[int, list[int]] = {}
        for i in range(len(pieces)):
            groups.setdefault(root(i), []).append(i)
        self.sections: list[Section] = []
        self._lanelets: dict[int, _LaneletShape] = {}
        for members in sorted(groups.values()):
            low = min(pieces[i].column for i in members)
            longest = max(members, key=lambda i: Polyline(pieces[i].centre).length)
            index = len(self.sections)
            ids = tuple(lid for i in members for lid in pieces[i].lane_ids)
            self.sections.append(Section(
                index, 1 + max(pieces[i].column for i in members) - low,
                Polyline(pieces[longest].centre), ids))
            for i in members:
                for lid in pieces[i].lane_ids:
                    self._lanelets[lid] = _shape(lane_map, lid, index, pieces[i].column - low)
        self._map = lane_map
        self._predecessors: dict[int, set[int]] = {lid: set() for lid in self._lanelets}
        for lane in lane_map.lanes:
            for nxt in lane.successors:
                self._predecessors[nxt].add(lane.lane_id)

    @classmethod
    def from_lanelet_network(cls, network: object) -> UrbanRoads:
        """Build the sections of a ``commonroad`` ``LaneletNetwork``."""
        return cls(LaneMap.from_lanelet_network(network))

    def lanelet_section(self, lanelet_id: int) -> tuple[int, int]:
        """Return the (section, column) of a lanelet."""
        shape = self._lanelets[lanelet_id]
        return shape.section, shape.column

    def sideways(self, before: int, after: int) -> bool:
        """
        Return whether moving from lanelet ``before`` to ``after`` is a move across the road.

        True for the left/right neighbour of ``before``, of its successors or of its
        predecessors (a change that crosses a joint between lanelets), never for a successor.
        """
        near = {before} | set(self._map.lane(before).successors) | self._predecessors[before]
        for lid in near:
            lane = self._map.lane(lid)
            if after in (lane.left_neighbour, lane.right_neighbour):
                return True
        return False

    def locate(self, centre_xy: np.ndarray, orientation: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """
        Find the lanelet of each position of one vehicle (rows in time order).

        :param centre_xy: (n, 2) vehicle centres
        :param orientation: (n,) vehicle headings (rad)
        :return: lanelet id (-1 where none holds the centre), fraction f of the lanelet's width
            from its left bound, lanelet heading (rad), each (n,)
        """
        n = len(centre_xy)
        ids = list(self._lanelets)
        frac = np.full((len(ids), n), np.nan)
        heading = np.zeros((len(ids), n))
        for k, lid in enumerate(ids):
            shape = self._lanelets[lid]
            near = np.flatnonzero(np.all((centre_xy >= shape.box[:2])
                                         & (centre_xy <= shape.box[2:]), axis=1))
            if near.size == 0:
                continue
            arc, offset, head = shape.centre.project(centre_xy[near])
            f = 0.5 + offset / np.interp(arc, shape.width_arc, shape.width)
            turn = np.abs(np.angle(np.exp(1j * (orientation[near] - head))))
            inside = ((arc >= -END_TOLERANCE_M) & (arc <= shape.centre.length + END_TOLERANCE_M)
                      & (f >= 0.0) & (f <= 1.0) & (turn <= MAX_HEADING_DIFF_RAD))
            frac[k, near[inside]] = f[inside]
            heading[k, near[inside]] = head[inside]
        lanelet = np.full(n, -1, dtype=np.int64)
        out_f, out_heading = np.zeros(n), np.zeros(n)
        previous = -1
        for row in range(n):
            held = np.flatnonzero(np.isfinite(frac[:, row]))
            if held.size == 0:
                previous = -1
                continue
            keep = [k for k in held if ids[k] == previous]
            k = keep[0] if keep else held[np.argmin(np.abs(frac[held, row] - 0.5))]
            previous = lanelet[row] = ids[k]
            out_f[row], out_heading[row] = frac[k, row], heading[k, row]
        return lanelet, out_f, out_heading


def _shape(lane_map: LaneMap, lanelet_id: int, section: int, column: int) -> _LaneletShape:
    """Precompute the centre line, widths and bounding box of one lanelet."""
    lane = lane_map.lane(lanelet_id)
    count = len(lane.centre)
    left, right = _resample(lane.left, count), _resample(lane.right, count)
    centre = Polyline(lane.centre)
    arc, _, _ = centre.project(lane.centre)
    points = np.concatenate((lane.left, lane.right))
    margin = END_TOLERANCE_M + 1.0
    box = np.concatenate((points.min(axis=0) - margin, points.max(axis=0) + margin))
    return _LaneletShape(lanelet_id, centre, arc, np.maximum(np.hypot(*(left - right).T), 0.5),
                         box, section, column)


def tracks(roads: UrbanRoads, frame: np.ndarray, centre_xy: np.ndarray,
           orientation: np.ndarray, length: float) -> list[dict[str, np.ndarray]]:
    """
    Cut one vehicle's rows into tracks in multi-lane sections (see the module docstring).

    :param roads: the sections of the vehicle's network
    :param frame: (n,) frames in time order
    :param centre_xy: (n, 2) centres
    :param orientation: (n,) headings (rad)
    :param length: vehicle length (m): s is that of the front bumper
    :return: per track its ``rows`` (indices into the inputs), ``section``, ``s``, ``d``,
        ``lane`` and ``lanelet_heading``
    """
    lanelet, frac, heading = roads.locate(centre_xy, orientation)
    section = np.full(len(frame), -1, dtype=np.int64)
    column = np.zeros(len(frame), dtype=np.int64)
    for row, lid in enumerate(lanelet):
        if lid >= 0:
            section[row], column[row] = roads.lanelet_section(int(lid))
    usable = section >= 0
    usable[usable] = [roads.sections[k].lane_count >= 2 for k in section[usable]]
    cut = np.ones(len(frame), dtype=bool)
    for row in range(1, len(frame)):
        if not (usable[row] and usable[row - 1]):
            continue
        same = frame[row] == frame[row - 1] + 1 and section[row] == section[row - 1]
        moved = column[row] != column[row - 1] and not roads.sideways(
            int(lanelet[row - 1]), int(lanelet[row]))
        cut[row] = not same or moved
    out = []
    starts = np.flatnonzero(cut & usable)
    for start in starts:
        stop = start + 1
        while stop < len(frame) and usable[stop] and not cut[stop]:
            stop += 1
        rows = np.arange(start, stop)
        k = int(section[start])
        front = centre_xy[rows] + 0.5 * length * np.column_stack(
            (np.cos(orientation[rows]), np.sin(orientation[rows])))
        s, _, _ = roads.sections[k].reference.project(front)
        f = np.clip(frac[rows], 0.0, _BELOW_ONE)
        out.append({'rows': rows, 'section': k, 's': s,
                    'd': (column[rows] + f) * LANE_WIDTH_M, 'lane': column[rows] + 1,
                    'lanelet_heading': heading[rows]})
    return out


def urban_site(recording: str) -> int:
    """
    Return the id site of a recording's map (``URBAN_SITES``), e.g. 2 for ``'USA_Peach-1'``.

    :raises ValueError: for a map without a site (its ids could clash with another map's)
    """
    site = URBAN_SITES.get(re.sub(r'-\d+$', '', recording))
    if site is None:
        raise ValueError(f'{recording}: map without a vehicle id site, add it to URBAN_SITES')
    return site


def build_recordings(name: str, number: int, vehicles: list, roads: UrbanRoads,
                     source_files: tuple[str, ...] = (), *, site: int) -> list[cri.Recording]:
    """
    Project the unique vehicles of one recording; return one recording per section.

    :param name: recording name, e.g. ``'USA_Lanker-1'``
    :param number: recording number (part of the vehicle ids)
    :param vehicles: vehicles with ``frame``, ``xy`` (centres), ``orientation``, ``velocity``,
        ``acceleration``, ``length``, ``width`` (``commonroad_import`` reads them)
    :param roads: the sections of the recording's lanelet network
    :param source_files: file names, recorded with each recording
    :param site: id site of the recording's map (:func:`urban_site`)
    :return: recordings of the sections that hold at least one track, in section order
    """
    base = cri.vehicle_id_base(number, site)
    columns: dict[int, list[dict[str, np.ndarray]]] = {}
    count = 0
    for veh in vehicles:
        for track in tracks(roads, veh.frame, veh.xy, veh.orientation, veh.length):
            count += 1
            if count >= cri.RECORDING_ID_FACTOR:
                raise ValueError(f'{name}: more than {cri.RECORDING_ID_FACTOR - 1} tracks')
            rows = track['rows']
            speed, accel = cri.along_lane(
                veh.velocity[rows], veh.acceleration[rows],
                np.cos(veh.orientation[rows] - track['lanelet_heading']))
            columns.setdefault(track['section'], []).append(cri.vehicle_columns(
                base + count, veh.frame[rows], track['s'], track['d'], speed,
                np.nan_to_num(accel), veh.length, veh.width, track['lane']))
    return [cri.Recording(name=f'{name}#{k}', lane_count=roads.sections[k].lane_count,
                          trajectories=cri.trajectories_from(columns[k]),
                          source_files=source_files) for k in sorted(columns)]


def import_urban(paths_or_folder: str | Path | list[str | Path]) -> list[cri.Recording]:
    """
    Read urban CommonRoad scenario files; return per recording and section a ``Recording``.

    Unsmoothed (v and a as reported, vd the central difference of d); see :func:`load_urban`.

    :param paths_or_folder: a folder of scenario files, one file, or a list of files/folders
    :raises ValueError: on an unexpected file name or time step or a map without an id site
    """
    groups: dict[tuple[str, int], list[Path]] = {}
    for path in cri._scenario_files(paths_or_folder):
        match = cri._FILE_NAME.match(path.name)
        if match is None:
            raise ValueError(f'unexpected scenario file name: {path.name}')
        groups.setdefault((match['recording'], int(match['number'])), []).append(path)
    out = []
    for (name, number), files in sorted(groups.items()):
        files.sort(key=lambda p: p.name)
        variants, roads = [], None
        for path in files:
            vehicles, network = cri._read_vehicles(path)
            variants.append(vehicles)
            if roads is None:  # the variants of a recording share their lanelet network
                roads = UrbanRoads.from_lanelet_network(network)
        unique = [veh for _, veh in cri._merge_variants(variants)]
        out += build_recordings(name, number, unique, roads, tuple(p.name for p in files),
                                site=urban_site(name))
    return out


def load_urban(*, input_mode: str = 'tracker') -> list[cri.Recording]:
    """
    Return the recordings (per section) of both urban archives of ``../shared/commonroad``.

    The unsmoothed import is cached in ``cache_dir('commonroad')`` keyed by the archives' sizes
    and modification times, this module's and the readers' ``_CACHE_VERSION``; the input mode is
    applied on every load. Vehicle ids are checked once, over both archives.

    :raises FileNotFoundError: if an archive is missing
    :raises ValueError: if two recordings (of either archive) share a vehicle id
    """
    recordings = []
    for parts in URBAN_TARBALLS:
        tarball = shared_file(*parts)
        if not tarball.is_file():
            raise FileNotFoundError(f'urban CommonRoad archive not found: {tarball}')
        cached = cri.import_cache_path([tarball], f'_urban_v{_CACHE_VERSION}')
        recordings += cri.cached_import(cached, lambda: import_urban(cri.unpack(tarball)))
    cri.check_unique_vehicle_ids(recordings)
    for rec in recordings:
        rec.trajectories = apply_input_mode(rec.trajectories, input_mode)
    return recordings
