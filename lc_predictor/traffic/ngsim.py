"""
NGSIM trajectory files: read the highway ``.txt`` and the portal CSV export, write ``.txt``.

NGSIM gives feet, ft/s and ft/s^2; this module is the one place where they are converted to
metres (``FEET_TO_M``), on reading, and back to feet on writing. ``Local_Y`` (front bumper along
the road) becomes ``s``, ``Local_X`` (lateral position of the front centre from the left edge)
becomes ``d``. Time is ``time_s = Frame_ID * FRAME_PERIOD_S``: frames are exactly 0.1 s apart,
while ``Global_Time`` (ms since 1970) is only an offset of it and is ignored on reading.

Gaps in a vehicle's frames are never interpolated. The vehicle is split into segments: the
first keeps its id, the k-th after it gets ``id + k * SEGMENT_ID_STRIDE``, so
:func:`source_vehicle_id` (``id % SEGMENT_ID_STRIDE``) recovers the NGSIM id.

I-80 conventions: lane 1 is the leftmost (HOV) lane, 6 the rightmost mainline lane, 7 the
on-ramp (``I80_LANE_COUNT = 6``).

The portal export holds several recording periods per site (Peachtree: 12:45 and 16:00) whose
Frame_IDs and Vehicle_IDs overlap. Rows are assigned to recordings by their start time
``Global_Time - Frame_ID * 100 ms`` and the k-th recording's frames are offset by
``k * RECORDING_FRAME_STRIDE``, so recordings never share a frame and a vehicle id reused in a
later recording becomes a separate segment (by the gap rule above).

The ``.txt`` parser is vectorised (token counts per line from the raw bytes, then one
``np.fromstring`` over the whole file); line-by-line parsing only runs to locate an error.
"""

from __future__ import annotations

import csv
import os
from pathlib import Path

from lc_predictor.traffic.causal_kinematics import apply_input_mode
from lc_predictor.traffic.neighbourhood import build_neighbourhoods, OLD_FOLLOWING, OLD_PRECEDING
from lc_predictor.traffic.smoothing import smooth_kinematics
from lc_predictor.traffic.trajectories import FRAME_PERIOD_S, Trajectories
import numpy as np

FEET_TO_M = 0.3048
I80_LANE_COUNT = 6
SEGMENT_ID_STRIDE = 1_000_000
RECORDING_FRAME_STRIDE = 10_000_000  # frame offset of the k-th recording of an export
RECORDING_GAP_MS = 10_000.0
NO_TIME_HEADWAY = 9999.99  # NGSIM's Time_Headway of a stopped vehicle or one without leader

TXT_COLUMNS = ('Vehicle_ID', 'Frame_ID', 'Total_Frames', 'Global_Time', 'Local_X', 'Local_Y',
               'Global_X', 'Global_Y', 'v_Length', 'v_Width', 'v_Class', 'v_Vel', 'v_Acc',
               'Lane_ID', 'Preceding', 'Following', 'Space_Headway', 'Time_Headway')
EXPORT_COLUMNS = ('Vehicle_ID', 'Frame_ID', 'Total_Frames', 'Global_Time', 'Local_X', 'Local_Y',
                  'Global_X', 'Global_Y', 'v_length', 'v_Width', 'v_Class', 'v_Vel', 'v_Acc',
                  'Lane_ID', 'O_Zone', 'D_Zone', 'Int_ID', 'Section_ID', 'Direction',
                  'Movement', 'Preceding', 'Following', 'Space_Headway', 'Time_Headway',
                  'Location')
_INTEGER_COLUMNS = ('Vehicle_ID', 'Frame_ID', 'Lane_ID')
_TXT_FORMAT = ' '.join(['%d'] * 4 + ['%.3f'] * 6 + ['%d'] + ['%.3f'] * 2 + ['%d'] * 3
                       + ['%.3f'] * 2)

PathLike = str | os.PathLike


class NgsimFormatError(ValueError):
    """An NGSIM file is malformed; the message names the file, the line and the problem."""


def source_vehicle_id(vehicle_id: np.ndarray) -> np.ndarray:
    """Return the original NGSIM id of (possibly split) vehicle ids below the stride."""
    return np.asarray(vehicle_id, dtype=np.int64) % SEGMENT_ID_STRIDE


def read_txt(path: PathLike, *, smooth: bool = True,
             input_mode: str | None = None) -> Trajectories:
    """
    Read an original 18-column NGSIM highway ``.txt`` file.

    :param path: the file.
    :param smooth: smooth positions and re-derive v, a, vd (:func:`smooth_kinematics`);
        otherwise v, a are the reported ones and vd is 0.
    :param input_mode: when given, replaces ``smooth``: ``'tracker'`` (raw positions, causal
        lateral speed) or ``'as-recorded'`` (smoothed), see
        :func:`lc_predictor.traffic.causal_kinematics.apply_input_mode`.
    :return: the trajectories in SI units, sorted by (vehicle_id, frame).
    :raises NgsimFormatError: on missing or extra columns, non-numeric fields or duplicates.
    """
    values, line_numbers = _parse_txt(Path(path).read_bytes(), str(path))
    columns = {name: values[:, i] for i, name in enumerate(TXT_COLUMNS)}
    return _to_trajectories(columns, line_numbers, str(path), smooth, input_mode)


def read_export_csv(path: PathLike, *, location: str | None = None,
                    smooth: bool = True, input_mode: str | None = None) -> Trajectories:
    """
    Read the data.transportation.gov CSV export (25 columns with a header).

    :param path: the file (UTF-8 with or without byte-order mark; rows in any order).
    :param location: site to keep (e.g. ``'peachtree'``, ``'i-80'``); may be omitted when the
        file holds a single site.
    :param smooth: as for :func:`read_txt`.
    :param input_mode: as for :func:`read_txt`.
    :return: the trajectories of that site in SI units, sorted by (vehicle_id, frame).
    :raises NgsimFormatError: on a malformed file or when the site is absent.
    """
    name = str(path)
    with open(path, newline='', encoding='utf-8-sig') as stream:
        reader = csv.reader(stream)
        header = next(reader, None)
        if header is None:
            raise NgsimFormatError(f'{name}: line 1: empty file, expected a header')
        header = [h.strip() for h in header]
        lookup = {h.lower(): i for i, h in enumerate(header)}
        missing = [c for c in EXPORT_COLUMNS if c.lower() not in lookup]
        if missing:
            raise NgsimFormatError(f'{name}: line 1: missing columns {missing}')
        loc_col = lookup['location']
        rows: list[list[str]] = []
        line_numbers: list[int] = []
        locations: set[str] = set()
        for row in reader:
            if not row:
                continue
            if len(row) != len(header):
                raise NgsimFormatError(
                    f'{name}: line {reader.line_num}: {len(row)} fields, expected {len(header)}')
            site = row[loc_col].strip()
            locations.add(site)
            if location is None or site == location:
                rows.append(row)
                line_numbers.append(reader.line_num)
    if location is None and len(locations) > 1:
        raise NgsimFormatError(
            f'{name}: several locations {sorted(locations)}, choose one with location=')
    if location is not None and location not in locations:
        raise NgsimFormatError(
            f'{name}: location {location!r} absent, present: {sorted(locations)}')
    columns = {}
    for column in TXT_COLUMNS:
        index = lookup[column.lower()]
        try:
            columns[column] = np.array([float(r[index].replace(',', '')) for r in rows])
        except ValueError:
            for row, line in zip(rows, line_numbers):
                _parse_field(row[index], name, line, column)
    columns['Frame_ID'] = columns['Frame_ID'] + RECORDING_FRAME_STRIDE * recording_index(
        columns['Global_Time'], columns['Frame_ID'])
    return _to_trajectories(columns, np.array(line_numbers, dtype=np.int64), name, smooth,
                            input_mode)


def recording_index(global_time_ms: np.ndarray, frame: np.ndarray) -> np.ndarray:
    """
    Return the index of the recording period of each row, in order of start time.

    A recording's start is ``Global_Time - Frame_ID * 100 ms``; starts closer than
    ``RECORDING_GAP_MS`` are the same recording.
    """
    start = np.asarray(global_time_ms, dtype=np.float64) - np.asarray(frame) * (
        FRAME_PERIOD_S * 1000.0)
    if start.size == 0:
        return np.zeros(0, dtype=np.int64)
    starts = np.unique(start)
    first_of_group = np.concatenate(([True], np.diff(starts) >= RECORDING_GAP_MS))
    group = np.cumsum(first_of_group) - 1
    return group[np.searchsorted(starts, start)].astype(np.int64)


def write_txt(traj: Trajectories, path: PathLike) -> None:
    """
    Write trajectories as an original 18-column NGSIM ``.txt`` file (metres -> feet).

    Columns the table does not carry are derived: Total_Frames = rows of the vehicle,
    Global_Time = time in ms, Global_X/Y = 0, v_Class from the length (1 motorcycle < 3 m,
    3 truck > 9 m, else 2 auto), Preceding/Following and the headways from the same-lane
    neighbours (0 and ``NO_TIME_HEADWAY`` where there is none).

    :param traj: the trajectories (SI units).
    :param path: the output file.
    """
    traj = traj.sorted_by_vehicle()
    n = len(traj)
    table = np.zeros((n, len(TXT_COLUMNS)))
    if n:
        unique_ids, counts = np.unique(traj.vehicle_id, return_counts=True)
        nbh = build_neighbourhoods(traj, lane_count=max(1, int(traj.lane.max())))
        # nbh rows are sorted by (frame, vehicle); map them back to traj's (vehicle, frame).
        back = np.lexsort((traj.vehicle_id, traj.frame))
        preceding = np.empty(n, dtype=np.int64)
        following = np.empty(n, dtype=np.int64)
        preceding_s = np.empty(n)
        preceding[back] = nbh.ids[:, OLD_PRECEDING]
        following[back] = nbh.ids[:, OLD_FOLLOWING]
        preceding_s[back] = nbh.s[:, OLD_PRECEDING]
        has_leader = preceding >= 0
        space = np.where(has_leader, preceding_s - traj.s, 0.0) / FEET_TO_M
        speed = traj.v / FEET_TO_M
        moving = has_leader & (speed > 0)
        time_headway = np.full(n, NO_TIME_HEADWAY)
        time_headway[moving] = space[moving] / speed[moving]
        v_class = np.where(traj.length < 3.0, 1, np.where(traj.length > 9.0, 3, 2))
        table[:, 0] = traj.vehicle_id
        table[:, 1] = traj.frame
        table[:, 2] = counts[np.searchsorted(unique_ids, traj.vehicle_id)]
        table[:, 3] = np.round(traj.time_s * 1000.0)
        table[:, 4] = traj.d / FEET_TO_M
        table[:, 5] = traj.s / FEET_TO_M
        table[:, 8] = traj.length / FEET_TO_M
        table[:, 9] = traj.width / FEET_TO_M
        table[:, 10] = v_class
        table[:, 11] = speed
        table[:, 12] = traj.a / FEET_TO_M
        table[:, 13] = traj.lane
        table[:, 14] = np.maximum(preceding, 0)
        table[:, 15] = np.maximum(following, 0)
        table[:, 16] = space
        table[:, 17] = time_headway
    np.savetxt(path, table, fmt=_TXT_FORMAT)


def _parse_txt(data: bytes, name: str) -> tuple[np.ndarray, np.ndarray]:
    """Parse whitespace-separated numbers into (rows, 18) and the rows' 1-based line numbers."""
    ncols = len(TXT_COLUMNS)
    buf = np.frombuffer(data, dtype=np.uint8)
    if buf.size == 0:
        return np.zeros((0, ncols)), np.zeros(0, dtype=np.int64)
    whitespace = np.zeros(256, dtype=bool)
    whitespace[[9, 10, 11, 12, 13, 32]] = True
    is_space = whitespace[buf]
    token_start = ~is_space
    token_start[1:] &= is_space[:-1]
    line_start = np.concatenate(([0], np.flatnonzero(buf == 10) + 1))
    line_start = line_start[line_start < buf.size]
    tokens = np.add.reduceat(token_start.view(np.uint8), line_start, dtype=np.int64)
    bad = np.flatnonzero((tokens != 0) & (tokens != ncols))
    if bad.size:
        line = int(bad[0]) + 1
        raise NgsimFormatError(
            f'{name}: line {line}: {tokens[bad[0]]} columns, expected {ncols}')
    line_numbers = np.flatnonzero(tokens) + 1
    try:
        values = np.fromstring(data.decode('latin-1'), sep=' ')
    except ValueError:
        values = np.zeros(0)
    if values.size != line_numbers.size * ncols or not np.isfinite(values).all():
        _locate_bad_field(data, name)
    return values.reshape(-1, ncols), line_numbers


def _locate_bad_field(data: bytes, name: str) -> None:
    """Raise the error for the first field that is not a finite number (slow path)."""
    for line, text in enumerate(data.decode('latin-1').split('\n'), start=1):
        for column, token in zip(TXT_COLUMNS, text.split()):
            _parse_field(token, name, line, column)
    raise NgsimFormatError(f'{name}: unreadable numbers')


def _parse_field(token: str, name: str, line: int, column: str) -> float:
    """Return a field as a finite float or raise NgsimFormatError naming the line."""
    try:
        value = float(token.replace(',', ''))
    except ValueError:
        value = float('nan')
    if not np.isfinite(value):
        raise NgsimFormatError(f'{name}: line {line}: {column} is not a number: {token!r}')
    return value


def _to_trajectories(columns: dict[str, np.ndarray], line_numbers: np.ndarray, name: str,
                     smooth: bool, input_mode: str | None = None) -> Trajectories:
    """Check ids, split vehicles at frame gaps, convert feet to SI, apply the input mode."""
    for column in _INTEGER_COLUMNS:
        values = columns[column]
        fractional = np.flatnonzero(values != np.round(values))
        if fractional.size:
            row = fractional[0]
            raise NgsimFormatError(
                f'{name}: line {line_numbers[row]}: {column} is not an integer: {values[row]}')
    vehicle = columns['Vehicle_ID'].astype(np.int64)
    frame = columns['Frame_ID'].astype(np.int64)
    negative = np.flatnonzero(vehicle < 0)
    if negative.size:
        row = negative[0]
        raise NgsimFormatError(f'{name}: line {line_numbers[row]}: negative Vehicle_ID')
    order = np.lexsort((frame, vehicle))
    vehicle, frame = vehicle[order], frame[order]
    same_vehicle = np.diff(vehicle) == 0
    step = np.diff(frame)
    duplicate = np.flatnonzero(same_vehicle & (step == 0))
    if duplicate.size:
        first, second = sorted(line_numbers[order[duplicate[0]:duplicate[0] + 2]])
        raise NgsimFormatError(
            f'{name}: line {second}: duplicate row for vehicle {vehicle[duplicate[0]]} '
            f'frame {frame[duplicate[0]]} (first at line {first})')
    # Segment number within each vehicle: count the gaps before each row.
    gap = np.concatenate(([False], same_vehicle & (step > 1)))
    new_vehicle = np.concatenate(([True], ~same_vehicle))
    gaps_so_far = np.cumsum(gap)
    segment = gaps_so_far - np.maximum.accumulate(np.where(new_vehicle, gaps_so_far, 0))
    segment_id = vehicle + segment * SEGMENT_ID_STRIDE
    if segment.any():
        starts = np.concatenate(([True], (np.diff(segment_id) != 0)))
        if np.unique(segment_id).size != np.count_nonzero(starts):
            raise NgsimFormatError(
                f'{name}: splitting vehicles at frame gaps gives ids that collide with '
                f'other vehicles (ids must stay below {SEGMENT_ID_STRIDE})')
    feet = {key: columns[key][order] * FEET_TO_M
            for key in ('Local_X', 'Local_Y', 'v_Length', 'v_Width', 'v_Vel', 'v_Acc')}
    traj = Trajectories(
        vehicle_id=segment_id,
        frame=frame,
        time_s=frame * FRAME_PERIOD_S,
        s=feet['Local_Y'],
        d=feet['Local_X'],
        v=feet['v_Vel'],
        a=feet['v_Acc'],
        length=feet['v_Length'],
        width=feet['v_Width'],
        lane=columns['Lane_ID'][order].astype(np.int64),
    )
    if gap.any():
        traj = traj.sorted_by_vehicle()
    if input_mode is not None:
        return apply_input_mode(traj, input_mode)
    if smooth:
        traj = smooth_kinematics(traj)
    return traj
