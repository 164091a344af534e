"""
Driving characteristics between stages: generic over the fields of ``Characteristics``.

Inside the core, characteristics are arrays keyed by the field names of
:class:`lc_predictor.estimation.characteristics.Characteristics` (what the features read, in
training and serving alike). The message calls three of them differently; every other field
keeps its name, so a field added to the dataclass and to the message passes through unchanged.
"""

from __future__ import annotations

from dataclasses import fields

from lc_predictor.estimation.characteristics import Characteristics
import numpy as np

# dataclass field -> DrivingCharacteristics message field, where they differ
MESSAGE_NAMES = {'exponent': 'acceleration_exponent', 'left_valid': 'left_lane_exists',
                 'right_valid': 'right_lane_exists'}
_FIELD_NAMES = {msg: name for name, msg in MESSAGE_NAMES.items()}


def characteristic_fields() -> tuple[str, ...]:
    """Return the field names of the Characteristics dataclass."""
    return tuple(f.name for f in fields(Characteristics))


def as_arrays(characteristics: Characteristics) -> dict[str, np.ndarray]:
    """Return every field of a Characteristics result as arrays keyed by field name."""
    return {name: np.asarray(getattr(characteristics, name)) for name in characteristic_fields()}


def to_message_values(characteristics: Characteristics) -> dict[str, np.ndarray]:
    """Return every field keyed by its message name (for ``characteristics_to_msg``)."""
    return {MESSAGE_NAMES.get(name, name): value
            for name, value in as_arrays(characteristics).items()}


def from_message_values(values: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Return message-named arrays (``characteristics_from_msg``) keyed by field name."""
    return {_FIELD_NAMES.get(name, name): np.asarray(value) for name, value in values.items()}


def align_characteristics(target_ids: np.ndarray, char_ids: np.ndarray,
                          values: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """
    Return characteristic arrays aligned with target_ids; targets without one are invalid.

    :param target_ids: the frame's targets (neighbourhood rows).
    :param char_ids: the vehicles the arrays of ``values`` describe.
    :param values: per-vehicle arrays (any keys; missing vehicles get 0 / False).
    :return: aligned arrays, ``idm_valid`` false where missing, and ``found``.
    """
    char_ids = np.asarray(char_ids, dtype=np.int64)
    position = {int(v): i for i, v in enumerate(char_ids.tolist())}
    index = np.array([position.get(int(v), -1) for v in np.asarray(target_ids).tolist()],
                     dtype=np.int64)
    found = index >= 0
    out = {}
    for name, column in values.items():
        column = np.asarray(column)
        picked = column[np.where(found, index, 0)] if column.size else \
            np.zeros(len(index), dtype=column.dtype)
        out[name] = np.where(found, picked, False if column.dtype == bool else 0)
    # an empty message gives float64 columns: cast, so that an empty frame does not raise
    out['idm_valid'] = np.asarray(out.get('idm_valid', np.zeros(len(index), bool)),
                                  dtype=bool) & found
    out['found'] = found
    return out
