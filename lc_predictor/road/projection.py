"""
Project map-frame positions and velocities onto the road: s, d, lane from the left, lane count.

The road frame is a curvilinear frame along one reference line, the centre line of the longest
leftmost lane piece, extended straight beyond its ends. A point has an arc length ``s_ref``
and a signed offset ``o`` (m, positive to the right of the driving direction) on it. At load
time every lane piece's bounds are sampled every ``step_m`` and stored as offsets over
``s_ref``, so that at run time a position only needs one nearest-segment search (KD tree on
the reference line) and one interpolation per piece; this handles curves as long as the
road stays within the reference line's radius of curvature.

With the pieces present at the point's s (lanes begin and end: on-ramps, lane drops), the lane
is the piece whose bounds hold the point (the nearest one if none does) and its index from
the left is 1 + the number of present pieces in columns to its left. As in
:mod:`lc_predictor.traffic.commonroad_import`, with ``f = (o - o_left) / (o_right - o_left)``
the point's fraction of its lane's local width, ``d = (lane - 1 + f) * lane_width_m``: lanes of
any width map onto uniform lanes, d stays continuous at the markings and
``lane == floor(d / lane_width_m) + 1`` on the road. s is that of the front bumper.
Velocities: ``v`` along the lane's heading, ``vd`` the rate of d (the component to the right,
scaled by ``lane_width_m / width``), ``a`` the acceleration along the lane and ``ad`` the rate
of that ``vd``: the acceleration to the right plus ``v^2`` times the lane's curvature (the
normal turns with the lane; a car that follows a bend has ``ad = 0``), scaled like ``vd``, less
``vd`` times the relative rate of the lane width.
"""

from __future__ import annotations

from dataclasses import dataclass

from lc_predictor.road.lane_map import LaneMap, LaneMapError, LanePiece
from lc_predictor.traffic.trajectories import LANE_WIDTH_M
import numpy as np

_BELOW_ONE = 1.0 - 1e-9  # keeps a car on a marking inside its lane: floor(d / W) + 1 == lane
_WINDOW = 3  # segments either side of the nearest KD-tree vertex that are checked


class Polyline:
    """
    A polyline with a smooth projection of many points (extended straight beyond its ends).

    Plain nearest-segment projection gives every point in the wedge outside a bend the same
    arc length (s sticks, then jumps; 0.3 m at 50 m from a 0.3 degree bend). Here the normal
    is interpolated linearly along each segment between the bisectors at its vertices, and a
    point's foot is where that normal passes through it: s and the offset are continuous and
    :meth:`point_at` inverts :meth:`project` exactly.
    """

    def __init__(self, points: np.ndarray, tree_spacing_m: float = 2.0) -> None:
        """
        Precompute segments, vertex normals and a KD tree of points tree_spacing_m apart.

        :param points: (m, 2) vertices, at least two distinct ones
        :param tree_spacing_m: spacing of the KD-tree samples along the line (m)
        """
        points = np.asarray(points, dtype=np.float64)
        points = points[np.concatenate(([True], np.hypot(*np.diff(points, axis=0).T) > 1e-9))]
        if len(points) < 2:
            raise LaneMapError('a polyline needs two distinct points')
        self.start = points[:-1]
        self.seg = np.diff(points, axis=0)
        self.seg_len = np.hypot(self.seg[:, 0], self.seg[:, 1])
        self.unit = self.seg / self.seg_len[:, None]
        self.arc0 = np.concatenate(([0.0], np.cumsum(self.seg_len)[:-1]))
        self.length = float(self.arc0[-1] + self.seg_len[-1])
        right = np.column_stack((self.unit[:, 1], -self.unit[:, 0]))
        vertex = np.concatenate((right[:1], right[:-1] + right[1:], right[-1:]))
        self.vertex_normal = vertex / np.hypot(vertex[:, 0], vertex[:, 1])[:, None]
        samples, owner = [], []
        for i, (start, seg_i, length) in enumerate(zip(self.start, self.seg, self.seg_len)):
            count = max(1, int(np.ceil(length / tree_spacing_m)))
            samples.append(start + np.linspace(0.0, 1.0, count, endpoint=False)[:, None] * seg_i)
            owner.append(np.full(count, i))
        samples.append(points[-1:])
        owner.append(np.array([len(self.seg) - 1]))
        from scipy.spatial import cKDTree  # only with a lane map: keeps node imports short
        self._tree = cKDTree(np.concatenate(samples))
        self._owner = np.concatenate(owner)

    def _normal(self, seg_i: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Return the unit normal (to the right) at fraction t of segments seg_i."""
        inside = np.clip(t, 0.0, 1.0)[..., None]
        n = (1.0 - inside) * self.vertex_normal[seg_i] + inside * self.vertex_normal[seg_i + 1]
        return n / np.linalg.norm(n, axis=-1, keepdims=True)

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """
        Return arc length of the foot, signed offset (positive right) and heading there.

        :param points: (n, 2) positions
        :return: three (n,) arrays: arc length (m), offset (m), heading (rad)
        """
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        count = len(self.seg)
        _, nearest = self._tree.query(points)
        cand = np.clip(self._owner[nearest][:, None] + np.arange(-_WINDOW, _WINDOW + 1),
                       0, count - 1)
        q = points[:, None, :] - self.start[cand]
        e = self.seg[cand]
        n0 = self.vertex_normal[cand]
        m = self.vertex_normal[cand + 1] - n0

        def cross(u: np.ndarray, w: np.ndarray) -> np.ndarray:
            return u[..., 0] * w[..., 1] - u[..., 1] * w[..., 0]

        # the foot's fraction t solves cross(q - t e, n0 + t m) = 0, a quadratic in t
        qa = -cross(e, m)
        qb = cross(q, m) - cross(e, n0)
        qc = cross(q, n0)
        root = np.sqrt(np.maximum(qb * qb - 4.0 * qa * qc, 0.0))
        half = -0.5 * (qb + np.where(qb >= 0.0, root, -root))
        with np.errstate(divide='ignore', invalid='ignore'):
            t1 = np.where(np.abs(half) > 1e-12, qc / half, np.inf)
            t2 = np.where(np.abs(qa) > 1e-12, half / qa, np.inf)
        t = np.where(np.abs(t1 - 0.5) <= np.abs(t2 - 0.5), t1, t2)
        straight = np.einsum('nwk,nwk->nw', q, self.unit[cand]) / self.seg_len[cand]
        before = (cand == 0) & (straight < 0.0)
        after = (cand == count - 1) & (straight > 1.0)
        t = np.where(before | after, straight, t)
        valid = (before | after | ((t >= -1e-9) & (t <= 1.0 + 1e-9))) & np.isfinite(t)
        t = np.where(valid, t, 0.5)
        gap = q - t[..., None] * e
        normal = self._normal(cand, t)
        offset = np.einsum('nwk,nwk->nw', gap, normal)
        miss = np.einsum('nwk,nwk->nw', gap, gap) - offset ** 2
        score = np.where(valid, np.abs(offset) + np.sqrt(np.maximum(miss, 0.0)), np.inf)
        best = np.argmin(score, axis=1)
        rows = np.arange(len(points))
        seg_i, t_best = cand[rows, best], t[rows, best]
        n = normal[rows, best]
        return (self.arc0[seg_i] + t_best * self.seg_len[seg_i], offset[rows, best],
                np.arctan2(n[:, 0], -n[:, 1]))

    def point_at(self, arc: np.ndarray, offset: np.ndarray) -> np.ndarray:
        """Return the (n, 2) positions at arc length arc and signed offset (inverse of project)."""
        arc = np.asarray(arc, dtype=np.float64).reshape(-1)
        seg_i = np.clip(np.searchsorted(self.arc0, arc, side='right') - 1, 0, len(self.seg) - 1)
        t = (arc - self.arc0[seg_i]) / self.seg_len[seg_i]
        foot = self.start[seg_i] + t[:, None] * self.seg[seg_i]
        normal = self._normal(seg_i, t)
        return foot + np.asarray(offset, dtype=np.float64).reshape(-1)[:, None] * normal


def smooth_reference(line: np.ndarray, spacing_m: float = 1.0,
                     window_m: float = 20.0) -> np.ndarray:
    """
    Resample a centre line every spacing_m and smooth it with a local quadratic fit.

    Mapped centre lines zig-zag by centimetres over short segments; near such kinks the normals
    of neighbouring segments cross a few metres from the line, where the projection would jump.
    The reference only carries s (lanes are located by their own bounds), so a smoothed copy
    loses nothing. A Savitzky-Golay fit of order 2 over window_m keeps straight lines and arcs
    (a moving average would shorten a 300 m radius by 5 cm).

    :param line: (m, 2) polyline
    :param spacing_m: resampling step (m)
    :param window_m: length of the fit window (m)
    :return: the smoothed polyline
    """
    line = _densify(line, spacing_m)
    arc = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(line, axis=0).T))))
    at = np.linspace(0.0, arc[-1], max(2, int(np.ceil(arc[-1] / spacing_m)) + 1))
    dense = np.column_stack((np.interp(at, arc, line[:, 0]), np.interp(at, arc, line[:, 1])))
    window = min(2 * int(round(0.5 * window_m / spacing_m)) + 1,
                 len(dense) - 1 + len(dense) % 2)
    if window < 5:
        return dense
    # Imported here, not at the top: scipy.signal takes about 1 s to import and only a lane map
    # (not the road-frame input of the nodes) needs it.
    from scipy.signal import savgol_filter
    return savgol_filter(dense, window, 2, axis=0, mode='interp')


def _smooth(values: np.ndarray, window: int) -> np.ndarray:
    """Return values smoothed by a quadratic fit over window samples (fewer than 5: as is)."""
    window = min(window + 1 - window % 2, values.size - 1 + values.size % 2)
    if window < 5:
        return values
    from scipy.signal import savgol_filter  # only with a lane map (see smooth_reference)
    return savgol_filter(values, window, 2, mode='interp')


def _densify(line: np.ndarray, step_m: float) -> np.ndarray:
    """Drop repeated points and insert points so that no segment is longer than step_m."""
    line = line[np.concatenate(([True], np.hypot(*np.diff(line, axis=0).T) > 1e-9))]
    out = [line[:1]]
    for a, b in zip(line[:-1], line[1:]):
        count = max(1, int(np.ceil(np.hypot(*(b - a)) / step_m)))
        out.append(a + np.linspace(0.0, 1.0, count + 1)[1:, None] * (b - a))
    return np.concatenate(out)


@dataclass(frozen=True)
class _PieceProfile:
    """A lane piece's bounds and heading as functions of the reference arc length."""

    s: np.ndarray  # stations (m), increasing
    left: np.ndarray  # offset of the left bound (m)
    right: np.ndarray  # offset of the right bound (m)
    heading: np.ndarray  # unwrapped heading of the centre line (rad)
    column: int
    lane_ids: tuple[int, ...]
    curvature: np.ndarray  # rate of the heading along the lane (1/m, positive turning left)
    width_slope: np.ndarray  # rate of the width along s (m/m)


@dataclass
class RoadState:
    """Objects projected onto the road (one entry per object, SI units)."""

    s: np.ndarray  # front bumper along the reference line (m)
    d: np.ndarray  # centre from the left road edge, uniform lanes (m, positive right)
    lane: np.ndarray  # 1 = leftmost lane present at s; 0 = off the road
    lane_count: np.ndarray  # lanes present at s
    v: np.ndarray  # speed along the lane (m/s)
    vd: np.ndarray  # rate of d (m/s, positive right)
    a: np.ndarray  # acceleration along the lane (m/s^2); NaN where not given
    heading: np.ndarray  # lane heading (rad)
    ad: np.ndarray | None = None  # rate of vd (m/s^2); NaN where no acceleration is given


class RoadProjection:
    """The curvilinear road frame of a lane map (see the module docstring)."""

    def __init__(self, lane_map: LaneMap, lane_width_m: float = LANE_WIDTH_M, *,
                 step_m: float = 1.0, presence_margin_m: float = 0.5,
                 off_road_margin_m: float = 1.0, heading_window_m: float = 40.0) -> None:
        """
        Build the profiles of all lane pieces along the reference line.

        :param lane_map: the lanes of one carriageway
        :param lane_width_m: width of the uniform lanes d is expressed in (m)
        :param step_m: sampling step of the bounds along the road (m)
        :param presence_margin_m: a piece counts as present this far beyond its ends (m)
        :param off_road_margin_m: a point further than this outside every lane is off the road
        :param heading_window_m: the lane headings are smoothed by a local quadratic fit over
            this length (m; 0: raw): mapped centre lines zig-zag by centimetres, and a heading
            taken from 1 m pieces of them turns by up to 0.01 rad from metre to metre, which
            is 0.3 m/s of made-up lateral speed at 30 m/s
        :raises LaneMapError: if a piece folds back along the reference line or two pieces of
            one column overlap
        """
        pieces = lane_map.pieces()
        self.lane_width_m = float(lane_width_m)
        self.presence_margin_m = float(presence_margin_m)
        self.off_road_margin_m = float(off_road_margin_m)
        self.heading_window_m = float(heading_window_m)
        self.frame_id = lane_map.frame_id
        leftmost = [p for p in pieces if p.column == 0]
        self.reference_piece = max(leftmost, key=lambda p: Polyline(p.centre).length)
        self.reference = Polyline(smooth_reference(self.reference_piece.centre))
        self.profiles = [self._profile(piece, step_m) for piece in pieces]
        self.columns = np.array(sorted({p.column for p in self.profiles}))
        for i, a in enumerate(self.profiles):
            for b in self.profiles[i + 1:]:
                overlap = min(a.s[-1], b.s[-1]) - max(a.s[0], b.s[0])
                if a.column == b.column and overlap > 1.0:
                    raise LaneMapError(f'lanes {a.lane_ids[0]} and {b.lane_ids[0]} overlap '
                                       f'by {overlap:.1f} m in the same place across the road')
        self._ends = np.array([[p.s[0], p.s[-1]] for p in self.profiles])
        self._column = np.array([p.column for p in self.profiles])

    def _profile(self, piece: LanePiece, step_m: float) -> _PieceProfile:
        """Sample a piece's bounds and heading over the reference arc length."""
        centre = _densify(piece.centre, step_m)
        s_c, _, _ = self.reference.project(centre)
        if np.any(np.diff(s_c) <= 0.0):
            raise LaneMapError(f'lane {piece.lane_ids[0]} does not run along the reference '
                               'line (folds back or is too far from it on a curve)')
        segment = np.unwrap(np.arctan2(*np.diff(centre, axis=0)[:, ::-1].T))
        # at a vertex, the mean of the two segments beside it (no half-segment lag)
        heading = np.concatenate((segment[:1], 0.5 * (segment[:-1] + segment[1:]), segment[-1:]))
        heading = _smooth(heading, int(round(self.heading_window_m / step_m)))
        offsets = []
        for bound in (piece.left, piece.right):
            s_b, o_b, _ = self.reference.project(_densify(bound, step_m))
            order = np.argsort(s_b, kind='stable')
            offsets.append(np.interp(s_c, s_b[order], o_b[order]))
        # the heading turns per metre driven along the lane (its own arc length, not the
        # reference's: off a bend's reference line the two differ by offset / radius)
        arc = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(centre, axis=0).T))))
        slopes = [np.gradient(f, x) if s_c.size > 1 else np.zeros(s_c.size)
                  for f, x in ((heading, arc), (offsets[1] - offsets[0], s_c))]
        return _PieceProfile(s_c, offsets[0], offsets[1], heading, piece.column, piece.lane_ids,
                             slopes[0], slopes[1])

    @property
    def lane_count(self) -> int:
        """Return the largest number of lanes side by side (columns of the map)."""
        return int(self.columns.size)

    def _present(self, s: np.ndarray) -> np.ndarray:
        """Return a (pieces, n) mask of the pieces present at each s."""
        margin = self.presence_margin_m
        return (s[None, :] >= self._ends[:, :1] - margin) & (s[None, :] <= self._ends[:, 1:]
                                                             + margin)

    def _ranks(self, present: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return each piece's 0-based lane index from the left and the lane count, (P, n)."""
        by_column = np.stack([present[self._column == c].any(axis=0) for c in self.columns])
        before = np.cumsum(by_column, axis=0) - by_column
        index = np.searchsorted(self.columns, self._column)
        return before[index], np.broadcast_to(by_column.sum(axis=0), present.shape[1:])

    def lane_count_at(self, s: np.ndarray) -> np.ndarray:
        """Return the number of lanes present at reference arc lengths s."""
        return self._ranks(self._present(np.asarray(s, dtype=np.float64).reshape(-1)))[1].copy()

    def _locate(self, s: np.ndarray, o: np.ndarray, extra: tuple[str, ...] = ()
                ) -> dict[str, np.ndarray]:
        """
        Find the lane of points at (s, o): piece, rank, fraction, width, heading, distance.

        :param extra: more profile fields (e.g. ``'curvature'``) to read at each point's piece,
            in the same pass over the pieces as the heading.
        """
        present = self._present(s)
        left = np.stack([np.interp(s, p.s, p.left) for p in self.profiles])
        right = np.stack([np.interp(s, p.s, p.right) for p in self.profiles])
        outside = np.maximum(np.maximum(left - o, o - right), 0.0)
        outside = np.where(present, outside, np.inf)
        off_centre = np.abs(o - 0.5 * (left + right))
        piece = np.argmin(outside * 1e3 + off_centre, axis=0)
        cols = np.arange(s.size)
        rank, count = self._ranks(present)
        rank = rank[piece, cols]
        width = right[piece, cols] - left[piece, cols]
        frac = (o - left[piece, cols]) / width
        # in a gap between two lanes' bounds, stay on the nearer lane's side of the marking
        frac = np.where(rank > 0, np.maximum(frac, 0.0), frac)
        frac = np.where(rank < count - 1, np.minimum(frac, _BELOW_ONE), frac)
        fields = ('heading',) + extra
        along = {name: np.zeros(s.size) for name in fields}
        for i, p in enumerate(self.profiles):
            mask = piece == i
            if mask.any():
                for name in fields:
                    along[name][mask] = np.interp(s[mask], p.s, getattr(p, name))
        return {'piece': piece, 'rank': rank, 'count': count.copy(), 'frac': frac,
                'width': width, 'outside': outside[piece, cols], **along}

    def _reference_coordinates(self, centre_xy: np.ndarray, front_xy: np.ndarray
                               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return s of the fronts and s, offset of the centres on the reference (one search)."""
        n = centre_xy.shape[0]
        s, o, _ = self.reference.project(np.concatenate(
            (np.asarray(front_xy, dtype=np.float64).reshape(-1, 2), centre_xy)))
        return s[:n], s[n:], o[n:]

    def project(self, centre_xy: np.ndarray, front_xy: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """
        Project vehicle positions onto the road (the nearest lane, also off the road).

        :param centre_xy: (n, 2) centres, which give lane and d
        :param front_xy: (n, 2) front-bumper midpoints, which give s
        :return: s (m), d (m), lane (1 = leftmost) and the lane heading (rad), each (n,)
        """
        centre_xy = np.asarray(centre_xy, dtype=np.float64).reshape(-1, 2)
        s_front, s_c, o_c = self._reference_coordinates(centre_xy, front_xy)
        where = self._locate(s_c, o_c)
        d = (where['rank'] + where['frac']) * self.lane_width_m
        return s_front, d, where['rank'] + 1, where['heading']

    def project_states(self, xy: np.ndarray, yaw: np.ndarray, length: np.ndarray,
                       velocity_xy: np.ndarray, acceleration_xy: np.ndarray | None = None
                       ) -> RoadState:
        """
        Project map-frame object states onto the road.

        :param xy: (n, 2) centres of the objects (m)
        :param yaw: (n,) heading of the objects (rad)
        :param length: (n,) lengths (m), to place the front bumper
        :param velocity_xy: (n, 2) velocity vectors in the map frame (m/s)
        :param acceleration_xy: (n, 2) acceleration vectors (m/s^2, NaN rows unknown) or None
        :return: the road states; ``lane`` is 0 where the centre lies more than
            ``off_road_margin_m`` outside every lane present at its s
        """
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        yaw = np.asarray(yaw, dtype=np.float64).reshape(-1)
        front = xy + 0.5 * np.asarray(length, dtype=np.float64).reshape(-1, 1) * np.column_stack(
            (np.cos(yaw), np.sin(yaw)))
        s_front, s_c, o_c = self._reference_coordinates(xy, front)
        where = self._locate(s_c, o_c, () if acceleration_xy is None
                             else ('curvature', 'width_slope'))
        tangent = np.column_stack((np.cos(where['heading']), np.sin(where['heading'])))
        normal = np.column_stack((tangent[:, 1], -tangent[:, 0]))
        velocity_xy = np.asarray(velocity_xy, dtype=np.float64).reshape(-1, 2)
        v = np.einsum('nk,nk->n', velocity_xy, tangent)
        scale = self.lane_width_m / where['width']
        vd = np.einsum('nk,nk->n', velocity_xy, normal) * scale
        if acceleration_xy is None:
            a, ad = np.full(len(xy), np.nan), np.full(len(xy), np.nan)
        else:
            acceleration_xy = np.asarray(acceleration_xy, np.float64).reshape(-1, 2)
            a = np.einsum('nk,nk->n', acceleration_xy, tangent)
            # d/dt of vd = (velocity . normal) * W / w: the normal turns at curvature * v
            ad = ((np.einsum('nk,nk->n', acceleration_xy, normal)
                   + where['curvature'] * v * v) * scale
                  - vd * where['width_slope'] * v / where['width'])
        on_road = where['outside'] <= self.off_road_margin_m
        return RoadState(
            s=s_front, d=(where['rank'] + where['frac']) * self.lane_width_m,
            lane=np.where(on_road, where['rank'] + 1, 0), lane_count=where['count'],
            v=v, vd=vd, a=a, heading=where['heading'], ad=ad)

    def centre_offset(self, s_centre: np.ndarray, d: np.ndarray, lane: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """
        Return the reference offset, lane heading and width of road coordinates (inverse of d).

        :param s_centre: (n,) reference arc length of the centres (m)
        :param d: (n,) lateral positions in uniform lanes (m)
        :param lane: (n,) lane index from the left at s (1 = leftmost)
        :return: offset o (m), lane heading (rad) and lane width (m), each (n,)
        :raises ValueError: if no lane with that index is present at some s
        """
        s_centre = np.asarray(s_centre, dtype=np.float64).reshape(-1)
        present = self._present(s_centre)
        rank, _ = self._ranks(present)
        match = present & (rank == np.asarray(lane).reshape(-1)[None, :] - 1)
        if not match.any(axis=0).all():
            raise ValueError('a lane index is not present at its s')
        piece = np.argmax(match, axis=0)
        frac = np.asarray(d, dtype=np.float64).reshape(-1) / self.lane_width_m - (
            np.asarray(lane).reshape(-1) - 1)
        o = np.empty(s_centre.size)
        heading = np.empty(s_centre.size)
        width = np.empty(s_centre.size)
        for i, p in enumerate(self.profiles):
            mask = piece == i
            if mask.any():
                left = np.interp(s_centre[mask], p.s, p.left)
                right = np.interp(s_centre[mask], p.s, p.right)
                o[mask] = left + frac[mask] * (right - left)
                width[mask] = right - left
                heading[mask] = np.interp(s_centre[mask], p.s, p.heading)
        return o, heading, width
