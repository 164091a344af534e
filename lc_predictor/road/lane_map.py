"""
A lane map: lanes as x, y polylines with their neighbours and successors, read from a file.

Two file formats are read, both into the same :class:`LaneMap`:

- a CommonRoad scenario (``.xml``): its lanelet network; each lanelet is one map lane;
- a YAML file for users without CommonRoad (``.yaml``/``.yml``)::

    format: lc_predictor.lane_map   # required, version 1
    version: 1
    frame_id: map                   # the frame of every x, y (m)
    lanes:
      - id: 11                      # any unique integer
        left: [[0.0, 3.5], [500.0, 3.5]]     # left bound in the driving direction, x y (m)
        right: [[0.0, 0.0], [500.0, 0.0]]    # right bound
        centre: [[0.0, 1.75], [500.0, 1.75]]  # optional: default halfway between the bounds
        left_neighbour: null        # id of the same-direction lane to the left (or null)
        right_neighbour: 12
        successors: [21]            # ids of the lanes that continue this one

Lanes are joined along one-to-one successor links into *lane pieces* (a lane of a road that
may begin or end: an on-ramp, a lane drop) and the pieces are given a column across the road
from their left/right neighbours; :mod:`lc_predictor.road.projection` turns that into s, d
and a lane index from the left.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

YAML_FORMAT = 'lc_predictor.lane_map'
YAML_VERSION = 1


class LaneMapError(ValueError):
    """A lane map file or network that cannot describe a one-way road."""


@dataclass(frozen=True)
class MapLane:
    """One lane of the map: bounds and centre line as (n, 2) polylines in the driving direction."""

    lane_id: int
    left: np.ndarray
    right: np.ndarray
    centre: np.ndarray
    left_neighbour: int | None = None
    right_neighbour: int | None = None
    successors: tuple[int, ...] = ()


@dataclass(frozen=True)
class LanePiece:
    """Map lanes joined along their successors; ``column`` counts across the road from the left."""

    lane_ids: tuple[int, ...]
    left: np.ndarray
    right: np.ndarray
    centre: np.ndarray
    column: int


def _polyline(value: object, what: str) -> np.ndarray:
    """Return a list of [x, y] as a finite (n, 2) array with n >= 2."""
    try:
        line = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise LaneMapError(f'{what}: not a list of [x, y] points') from err
    if line.ndim != 2 or line.shape[1] != 2 or line.shape[0] < 2:
        raise LaneMapError(f'{what}: expected at least two [x, y] points, got shape {line.shape}')
    if not np.isfinite(line).all():
        raise LaneMapError(f'{what}: non-finite coordinate')
    return line


def _resample(line: np.ndarray, count: int) -> np.ndarray:
    """Return count points evenly spaced by arc length along a polyline."""
    arc = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(line, axis=0).T))))
    at = np.linspace(0.0, arc[-1], count)
    return np.column_stack((np.interp(at, arc, line[:, 0]), np.interp(at, arc, line[:, 1])))


def _join(parts: list[np.ndarray]) -> np.ndarray:
    """Concatenate polylines, dropping a point repeated where one ends and the next begins."""
    out = [parts[0]]
    for part in parts[1:]:
        if np.allclose(out[-1][-1], part[0]):
            part = part[1:]
        out.append(part)
    return np.concatenate(out)


@dataclass
class LaneMap:
    """The lanes of one carriageway (one driving direction) in a map frame."""

    lanes: list[MapLane]
    frame_id: str = 'map'
    _by_id: dict[int, MapLane] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        """Check ids and references."""
        if not self.lanes:
            raise LaneMapError('a lane map needs at least one lane')
        self._by_id = {}
        for lane in self.lanes:
            if lane.lane_id in self._by_id:
                raise LaneMapError(f'lane id {lane.lane_id} appears twice')
            self._by_id[lane.lane_id] = lane
        for lane in self.lanes:
            for ref in (lane.left_neighbour, lane.right_neighbour, *lane.successors):
                if ref is not None and ref not in self._by_id:
                    raise LaneMapError(f'lane {lane.lane_id} refers to unknown lane {ref}')

    def lane(self, lane_id: int) -> MapLane:
        """Return the lane with this id."""
        return self._by_id[lane_id]

    @classmethod
    def from_lanelet_network(cls, network: object, frame_id: str = 'map') -> LaneMap:
        """
        Take the lanelets of a CommonRoad network as lanes (same-direction neighbours only).

        :param network: a ``commonroad.scenario.lanelet.LaneletNetwork``
        :param frame_id: the frame of its coordinates
        """
        lanes = []
        known = {ll.lanelet_id for ll in network.lanelets}
        for ll in network.lanelets:
            left = ll.adj_left if ll.adj_left_same_direction and ll.adj_left in known else None
            right = (ll.adj_right if ll.adj_right_same_direction and ll.adj_right in known
                     else None)
            lanes.append(MapLane(
                lane_id=int(ll.lanelet_id), left=np.asarray(ll.left_vertices, np.float64),
                right=np.asarray(ll.right_vertices, np.float64),
                centre=np.asarray(ll.center_vertices, np.float64),
                left_neighbour=left, right_neighbour=right,
                successors=tuple(int(s) for s in ll.successor or () if s in known)))
        return cls(lanes, frame_id)

    @classmethod
    def from_commonroad_file(cls, path: str | Path) -> LaneMap:
        """Read the lanelet network of a CommonRoad scenario file."""
        from commonroad.common.file_reader import CommonRoadFileReader
        scenario, _ = CommonRoadFileReader(str(path)).open()
        return cls.from_lanelet_network(scenario.lanelet_network)

    @classmethod
    def from_dict(cls, data: object) -> LaneMap:
        """
        Build a lane map from the parsed YAML format (see the module docstring).

        :raises LaneMapError: on a missing or malformed entry
        """
        if not isinstance(data, dict) or data.get('format') != YAML_FORMAT:
            raise LaneMapError(f'not a lane map: expected "format: {YAML_FORMAT}"')
        if data.get('version') != YAML_VERSION:
            raise LaneMapError(f'unsupported lane map version {data.get("version")!r}')
        entries = data.get('lanes')
        if not isinstance(entries, list) or not entries:
            raise LaneMapError('"lanes" must be a non-empty list')
        lanes = []
        for i, entry in enumerate(entries):
            if not isinstance(entry, dict) or 'id' not in entry:
                raise LaneMapError(f'lane #{i}: needs an "id"')
            what = f'lane {entry["id"]}'
            left = _polyline(entry.get('left'), f'{what} left')
            right = _polyline(entry.get('right'), f'{what} right')
            if entry.get('centre') is not None:
                centre = _polyline(entry['centre'], f'{what} centre')
            else:
                count = max(len(left), len(right))
                centre = 0.5 * (_resample(left, count) + _resample(right, count))
            try:
                lanes.append(MapLane(
                    lane_id=int(entry['id']), left=left, right=right, centre=centre,
                    left_neighbour=_optional_id(entry.get('left_neighbour')),
                    right_neighbour=_optional_id(entry.get('right_neighbour')),
                    successors=tuple(int(s) for s in entry.get('successors') or ())))
            except (TypeError, ValueError) as err:
                raise LaneMapError(f'{what}: ids must be integers') from err
        return cls(lanes, str(data.get('frame_id', 'map')))

    @classmethod
    def from_yaml(cls, path: str | Path) -> LaneMap:
        """Read a lane map in the YAML format of the module docstring."""
        with open(path, encoding='utf-8') as stream:
            try:
                data = yaml.safe_load(stream)
            except yaml.YAMLError as err:
                raise LaneMapError(f'{path}: not valid YAML ({err})') from err
        return cls.from_dict(data)

    def pieces(self) -> list[LanePiece]:
        """
        Join lanes along one-to-one successor links and order the pieces across the road.

        A link is followed only when it is the lane's only successor and the successor's only
        predecessor; at a merge or split the pieces end and new ones begin. A piece's column is
        one more than that of a piece its lanes have on their left (one less than on their right).

        :raises LaneMapError: if the neighbours give a piece two different columns
        """
        predecessors: dict[int, list[int]] = {lane.lane_id: [] for lane in self.lanes}
        for lane in self.lanes:
            for nxt in lane.successors:
                predecessors[nxt].append(lane.lane_id)

        def follows(lane_id: int) -> int | None:
            succ = self._by_id[lane_id].successors
            if len(succ) == 1 and len(predecessors[succ[0]]) == 1:
                return succ[0]
            return None

        continued = {nxt for lane in self.lanes if (nxt := follows(lane.lane_id)) is not None}
        chains: list[list[int]] = []
        for lane in self.lanes:
            if lane.lane_id in continued:
                continue
            chain = [lane.lane_id]
            while (nxt := follows(chain[-1])) is not None and nxt not in chain:
                chain.append(nxt)
            chains.append(chain)
        placed = {lid for chain in chains for lid in chain}
        for lane in self.lanes:  # a closed loop of successors has no first lane
            if lane.lane_id not in placed:
                raise LaneMapError(f'lane {lane.lane_id} lies on a closed loop of successors')
        columns = self._columns(chains)
        out = []
        for i, chain in enumerate(chains):
            parts = [self._by_id[lid] for lid in chain]
            out.append(LanePiece(tuple(chain), _join([p.left for p in parts]),
                                 _join([p.right for p in parts]),
                                 _join([p.centre for p in parts]), columns[i]))
        return out

    def _columns(self, chains: list[list[int]]) -> list[int]:
        """Give each chain a column (0 = leftmost) from the neighbour links of its lanes."""
        chain_of = {lid: i for i, chain in enumerate(chains) for lid in chain}
        links: dict[int, list[tuple[int, int]]] = {i: [] for i in range(len(chains))}
        for lane in self.lanes:
            here = chain_of[lane.lane_id]
            for other, step in ((lane.left_neighbour, -1), (lane.right_neighbour, 1)):
                if other is not None and chain_of[other] != here:
                    links[here].append((chain_of[other], step))
                    links[chain_of[other]].append((here, -step))
        column: dict[int, int] = {}
        for start in range(len(chains)):
            if start in column:
                continue
            column[start] = 0
            todo = [start]
            while todo:
                here = todo.pop()
                for other, step in links[here]:
                    want = column[here] + step
                    if other not in column:
                        column[other] = want
                        todo.append(other)
                    elif column[other] != want:
                        raise LaneMapError(
                            f'lanes {chains[other][0]} and {chains[here][0]}: neighbours '
                            'disagree on the order across the road')
        low = min(column.values())
        return [column[i] - low for i in range(len(chains))]


def _optional_id(value: object) -> int | None:
    """Return an id or None."""
    return None if value is None else int(value)


def load_lane_map(path: str | Path) -> LaneMap:
    """
    Read a lane map file: CommonRoad ``.xml`` or the YAML format of this module.

    :raises LaneMapError: on an unknown suffix or an invalid file
    """
    path = Path(path)
    if not path.is_file():
        raise LaneMapError(f'lane map file not found: {path}')
    suffix = path.suffix.lower()
    if suffix == '.xml':
        return LaneMap.from_commonroad_file(path)
    if suffix in ('.yaml', '.yml'):
        return LaneMap.from_yaml(path)
    raise LaneMapError(f'{path}: expected a CommonRoad .xml or a lane map .yaml')
