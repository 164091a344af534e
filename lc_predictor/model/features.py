"""
Per-step feature vectors of the LSTM input and their normalisation.

The paper feeds, per 0.1 s step, the sensing vector Z (seven vehicles x [position, velocity,
lane] = 21 values) and the characteristics Z^ (T, a, I_lcl, I_lcr = 4 values). Its text says
24 x 30 inputs but 21 + 4 = 25: this module uses 25.

A *layout* is a named, ordered list of feature names; it is stored in the checkpoint and a model
refuses inputs of another layout. Layouts:

- ``P_A`` (relative sensing + characteristics, 25), the default. Absolute road position and
  lane number mean nothing on another road, so the target contributes its speed and whether a
  left / right lane exists; each neighbour slot contributes its gap ``s_k - s_target`` (m), its
  speed difference ``v_k - v_target`` (m/s) and its presence flag (absent neighbours have gap and
  speed difference 0 and presence 0: the mask, not a magic distance, says it is absent).
- ``P_B`` (relative sensing only, 21).
- ``P_C`` (``P_A`` + the target's lateral offset in its lane and its lateral speed, 27).
- ``P_D`` (``P_C`` without the characteristics: relative sensing + lateral offset and speed,
  23). ``P_C`` vs ``P_D`` asks "do the characteristics help" of two layouts with the lateral cue
  (``P_A`` and ``P_B``, without it, collapsed to lane keeping on real data in earlier runs).
- ``RAW_A`` (the paper's encoding: absolute s, v, lane of the seven slots + characteristics, 25).

Characteristics that the estimator marks invalid (or that are not finite) become NaN here and
are replaced by the training mean (0 after normalisation) by :class:`Normalisation`. An incentive
towards a lane that does not exist is NaN whatever the characteristics say: the
neighbourhood's ``left_lane_exists``/``right_lane_exists`` decide, so the estimator's
``Characteristics`` (training, ``left_valid``), the node's message arrays (``left_lane_exists``)
and a dict without flags give the same row (issue 12: it was NaN in training, a raw 0 online).
All inputs are SI (m, m/s, m/s^2); the NGSIM feet conversion happens in the readers.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

SLOTS = ('target', 'old_preceding', 'old_following', 'left_preceding', 'left_following',
         'right_preceding', 'right_following')
NEIGHBOUR_SLOTS = SLOTS[1:]

CHARACTERISTICS = ('T', 'a', 'I_lcl', 'I_lcr')
# estimator output name of each characteristic feature
CHARACTERISTIC_SOURCES = {
    'T': 'time_headway',
    'a': 'max_acceleration',
    'I_lcl': 'incentive_left',
    'I_lcr': 'incentive_right',
}
# estimator validity flags of each characteristic feature, by the dataclass field name first and
# then by the DrivingCharacteristics message name (an absent flag means valid)
CHARACTERISTIC_VALIDITY = {'T': ('idm_valid',), 'a': ('idm_valid',),
                           'I_lcl': ('left_valid', 'left_lane_exists'),
                           'I_lcr': ('right_valid', 'right_lane_exists')}
# neighbourhood column without which a characteristic is undefined (no lane, no incentive)
CHARACTERISTIC_LANE = {'I_lcl': 'left_lane_exists', 'I_lcr': 'right_lane_exists'}

_RELATIVE_SENSING = (
    ('target.v', 'target.left_lane_exists', 'target.right_lane_exists')
    + tuple(f'{slot}.{q}' for slot in NEIGHBOUR_SLOTS for q in ('ds', 'dv', 'present')))
_RAW_SENSING = tuple(f'{slot}.{q}' for slot in SLOTS for q in ('s', 'v', 'lane'))
LATERAL = ('target.lateral_offset', 'target.vd')  # the target's lateral cue

LAYOUTS: dict[str, tuple[str, ...]] = {
    'P_A': _RELATIVE_SENSING + CHARACTERISTICS,
    'P_B': _RELATIVE_SENSING,
    'P_C': _RELATIVE_SENSING + CHARACTERISTICS + LATERAL,
    'P_D': _RELATIVE_SENSING + LATERAL,
    'RAW_A': _RAW_SENSING + CHARACTERISTICS,
}


def has_lateral(features: Sequence[str]) -> bool:
    """Return whether a feature list holds the target's whole lateral cue (:data:`LATERAL`)."""
    return all(name in features for name in LATERAL)


def layout_features(layout: str) -> tuple[str, ...]:
    """
    Return the feature names of a named layout.

    :param layout: one of :data:`LAYOUTS`.
    :return: the ordered feature names.
    """
    try:
        return LAYOUTS[layout]
    except KeyError:
        raise ValueError(f'unknown feature layout {layout!r}, known: {sorted(LAYOUTS)}') from None


def _field(characteristics: Any, name: str) -> np.ndarray | None:
    """Return a column of a characteristics mapping or dataclass, ``None`` when absent."""
    if isinstance(characteristics, Mapping):
        return characteristics.get(name)
    return getattr(characteristics, name, None)


def _characteristic(nbh: Any, characteristics: Any, name: str) -> np.ndarray:
    """Return one characteristic column with invalid entries as NaN."""
    n = len(nbh)
    if characteristics is None:
        return np.full(n, np.nan)
    column = np.array(_field(characteristics, CHARACTERISTIC_SOURCES[name]), dtype=np.float64)
    column = column.reshape(n)
    for flag in CHARACTERISTIC_VALIDITY[name]:
        valid = _field(characteristics, flag)
        if valid is not None:
            column[~np.asarray(valid, dtype=bool).reshape(n)] = np.nan
            break
    if name in CHARACTERISTIC_LANE:
        column[~np.asarray(getattr(nbh, CHARACTERISTIC_LANE[name]), dtype=bool)] = np.nan
    column[~np.isfinite(column)] = np.nan
    return column


def _feature_column(nbh: Any, characteristics: Any,
                    name: str) -> np.ndarray:
    """Compute one named feature for every neighbourhood row."""
    if name in CHARACTERISTICS:
        return _characteristic(nbh, characteristics, name)
    slot_name, quantity = name.split('.')
    k = SLOTS.index(slot_name)
    present = np.asarray(nbh.present[:, k], dtype=bool)
    if quantity == 'present':
        return present.astype(np.float64)
    if quantity == 'left_lane_exists':
        return np.asarray(nbh.left_lane_exists, dtype=np.float64)
    if quantity == 'right_lane_exists':
        return np.asarray(nbh.right_lane_exists, dtype=np.float64)
    if quantity == 'ds':
        return np.where(present, nbh.s[:, k] - nbh.s[:, 0], 0.0)
    if quantity == 'dv':
        return np.where(present, nbh.v[:, k] - nbh.v[:, 0], 0.0)
    if quantity in ('s', 'v', 'lane', 'lateral_offset', 'vd'):
        return np.where(present, np.asarray(getattr(nbh, quantity)[:, k], dtype=np.float64), 0.0)
    raise ValueError(f'unknown feature {name!r}')


def row_features(nbh: Any, characteristics: Any,
                 features: tuple[str, ...] | list[str]) -> np.ndarray:
    """
    Compute the feature matrix of all neighbourhood rows.

    :param nbh: a ``Neighbourhoods`` table (or any object with its columns).
    :param characteristics: the estimator's per-row arrays (``time_headway``,
        ``max_acceleration``, ``incentive_left``, ``incentive_right`` and the validity flags
        ``idm_valid``, ``left_valid``, ``right_valid``; the message names ``left_lane_exists``,
        ``right_lane_exists`` are read too) as a ``Characteristics`` dataclass or a mapping,
        or ``None`` when the layout needs none.
    :param features: the feature names, e.g. ``layout_features('P_A')``.
    :return: float32 array (N, len(features)); invalid characteristics are NaN, values beyond
        float32 (absurd positions the sanitiser passes) inf, both normalised to 0.
    """
    with np.errstate(over='ignore', invalid='ignore'):  # absent slots' inf-inf, float32 casts
        columns = [_feature_column(nbh, characteristics, name) for name in features]
        return np.stack(columns, axis=1).astype(np.float32) if columns else \
            np.zeros((len(nbh), 0))


@dataclass
class Normalisation:
    """Per-feature affine normalisation ``(x - mean) / std``, fitted on training data only."""

    mean: np.ndarray  # (F,) float32
    std: np.ndarray  # (F,) float32

    @classmethod
    def fit(cls, x: np.ndarray) -> Normalisation:
        """
        Fit mean and standard deviation per feature, ignoring NaN.

        :param x: array (..., F) of training feature vectors.
        :return: the fitted normalisation (std 1 for constant or all-NaN features).
        """
        flat = np.asarray(x, dtype=np.float64).reshape(-1, x.shape[-1])
        finite = np.isfinite(flat)
        count = finite.sum(axis=0)
        safe = np.where(finite, flat, 0.0)
        mean = np.divide(safe.sum(axis=0), count, out=np.zeros(flat.shape[1]), where=count > 0)
        var = np.divide((np.where(finite, flat - mean, 0.0) ** 2).sum(axis=0), count,
                        out=np.ones(flat.shape[1]), where=count > 0)
        std = np.sqrt(var)
        std[std < 1e-6] = 1.0
        return cls(mean.astype(np.float32), std.astype(np.float32))

    def apply(self, x: np.ndarray) -> np.ndarray:
        """
        Normalise feature vectors; NaN (invalid) entries become 0, the training mean.

        :param x: array (..., F).
        :return: float32 array of the same shape.
        """
        z = (np.asarray(x, dtype=np.float32) - self.mean) / self.std
        return np.nan_to_num(z, nan=0.0, posinf=0.0, neginf=0.0).astype(np.float32)
