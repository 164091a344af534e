"""
Savitzky-Golay smoothing of positions and re-derived speeds and accelerations.

NGSIM speeds and accelerations are differentiated video positions and are noisy. Following the
usual practice for NGSIM, ``s`` and ``d`` of each contiguous vehicle segment are smoothed with a
Savitzky-Golay filter (a local least-squares polynomial of degree ``polyorder`` over a window of
``window_s`` seconds), and ``v = ds/dt``, ``a = d2s/dt2`` and ``vd = dd/dt`` are the derivatives
of the same local polynomial. Near the ends of a segment the polynomial fitted to the first (or
last) full window is evaluated, as ``scipy.signal.savgol_filter(..., mode='interp')`` does.

The filter is evaluated for all segments at once: every sample is a fixed linear combination of
the ``W`` samples of its window, with weights that depend only on the sample's position in that
window, so each output is ``W`` vectorised multiply-adds over the whole table.

Short segments (fewer samples than the window, at least two): one polynomial of degree
``min(polyorder, n - 1)`` is fitted to the whole segment and evaluated at every sample (``a`` is 0
when that degree is below 2). Single-sample segments keep ``s``, ``d``, the raw ``v``/``a`` and get
``vd = 0``. A segment is a run of rows of one vehicle with consecutive frames.
"""

from __future__ import annotations

from lc_predictor.traffic.trajectories import FRAME_PERIOD_S, Trajectories
import numpy as np
from scipy.signal import savgol_coeffs

DEFAULT_WINDOW_S = 1.5
DEFAULT_POLYORDER = 3


def window_samples(window_s: float, period_s: float = FRAME_PERIOD_S) -> int:
    """Return the odd number of samples of a window of ``window_s`` seconds (at least 3)."""
    samples = int(round(window_s / period_s))
    samples = max(samples, 3)
    return samples if samples % 2 else samples + 1


def savgol_matrices(window: int, polyorder: int,
                    period_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Return the weights of value, first and second derivative for every window position.

    The weights are scipy's (:func:`scipy.signal.savgol_coeffs` evaluated at each position).

    :param window: number of samples of the window.
    :param polyorder: degree of the local polynomial (below ``window``).
    :param period_s: sample period.
    :return: three ``(window, window)`` arrays; row j gives the weights of the window samples
        for the fitted value (derivatives) at the window's j-th sample.
    """
    return tuple(
        np.array([savgol_coeffs(window, polyorder, deriv=deriv, delta=period_s, pos=j,
                                use='dot') for j in range(window)])
        for deriv in (0, 1, 2))


def segment_starts(traj: Trajectories) -> np.ndarray:
    """Return a mask, on rows sorted by (vehicle_id, frame), of the first row of each segment."""
    start = np.ones(len(traj), dtype=bool)
    start[1:] = (np.diff(traj.vehicle_id) != 0) | (np.diff(traj.frame) != 1)
    return start


def smooth_kinematics(traj: Trajectories, *, window_s: float = DEFAULT_WINDOW_S,
                      polyorder: int = DEFAULT_POLYORDER) -> Trajectories:
    """
    Smooth ``s`` and ``d`` per vehicle segment and re-derive ``v``, ``a`` and ``vd``.

    :param traj: the table (any row order); ``v_raw``/``a_raw`` are carried over unchanged.
    :param window_s: length of the Savitzky-Golay window in seconds.
    :param polyorder: degree of the local polynomial.
    :return: a new table with the rows in the input's order.
    """
    window = window_samples(window_s)
    if not 0 <= polyorder < window:
        raise ValueError(f'polyorder {polyorder} must lie in [0, {window})')
    n = len(traj)
    order = np.lexsort((traj.frame, traj.vehicle_id))
    srt = traj.select(order)
    start_mask = segment_starts(srt)
    starts = np.flatnonzero(start_mask)
    lengths = np.diff(np.append(starts, n))
    seg_of_row = np.cumsum(start_mask) - 1
    pos_in_seg = np.arange(n) - starts[seg_of_row]

    s, d = srt.s.copy(), srt.d.copy()
    v, a, vd = srt.v_raw.copy(), srt.a_raw.copy(), np.zeros(n)
    effective = np.minimum(lengths, window)[seg_of_row]
    for w in np.unique(effective):
        if w < 2:
            continue
        rows = np.flatnonzero(effective == w)
        seg_len = lengths[seg_of_row[rows]]
        half = (w - 1) // 2
        # First sample of each row's window, clipped inside its segment.
        first = np.clip(pos_in_seg[rows] - half, 0, seg_len - w)
        base = starts[seg_of_row[rows]] + first
        j = pos_in_seg[rows] - first
        value, deriv1, deriv2 = savgol_matrices(int(w), min(polyorder, int(w) - 1),
                                                FRAME_PERIOD_S)
        out = np.zeros((5, rows.shape[0]))
        for k in range(w):
            sk, dk = srt.s[base + k], srt.d[base + k]
            out[0] += value[j, k] * sk
            out[1] += deriv1[j, k] * sk
            out[2] += deriv2[j, k] * sk
            out[3] += value[j, k] * dk
            out[4] += deriv1[j, k] * dk
        s[rows], v[rows], a[rows], d[rows], vd[rows] = out

    inverse = np.empty(n, dtype=np.int64)
    inverse[order] = np.arange(n)
    columns = {name: getattr(srt, name) for name in Trajectories.column_names()}
    columns.update(s=s, d=d, v=v, a=a, vd=vd)
    return Trajectories(**{name: col[inverse] for name, col in columns.items()})
