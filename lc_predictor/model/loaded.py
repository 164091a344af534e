"""
A loaded model and its metadata checks, shared by the torch (.pt) and numpy (.npz) readers.

Torch-free, so that the nodes can load the numpy export without importing torch:
:class:`LoadedModel` holds either a torch ``LaneChangeLSTM`` (training, offline evaluation) or a
:class:`~lc_predictor.model.numpy_lstm.NumpyLSTM` (the nodes), and :func:`check_metadata` refuses
a file of another format version, feature layout or class list, whichever reader read it.
"""

from __future__ import annotations

from dataclasses import dataclass
import hashlib
from pathlib import Path
from typing import Any, Mapping

from lc_predictor.maneuvers import CLASS_NAMES
from lc_predictor.model.features import Normalisation

FORMAT = 'lc_predictor.lane_change_lstm'
VERSION = 2
READABLE_VERSIONS = (1, 2)


class ModelError(Exception):
    """A checkpoint that cannot be used: wrong format, version or feature layout."""


@dataclass
class LoadedModel:
    """A model ready for inference, with everything it needs to prepare its input."""

    model: Any  # LaneChangeLSTM (torch) or NumpyLSTM: both have forward_heads
    normalisation: Normalisation
    feature_names: tuple[str, ...]
    layout: str
    horizon_s: float
    steps: int  # the window rule's full window (30, see model.online.window_length)
    training: dict
    metrics: dict
    ttlc_edges: tuple[float, ...] | None = None  # bin edges (s) of the TTLC head, if any
    restart_steps: int = 1  # the window rule's restart period (1: sliding windows, older models)


def check_metadata(path: Path, meta: Mapping[str, Any],
                   feature_names: tuple[str, ...] | list[str] | None) -> None:
    """
    Refuse a model whose stored feature layout or classes are not the caller's.

    :param path: the file, for the message.
    :param meta: ``feature_names``, ``layout`` and ``class_names`` as stored.
    :param feature_names: the layout the caller will feed; ``None`` accepts the stored one.
    :raises ModelError: naming what differs.
    """
    stored = tuple(meta['feature_names'])
    if feature_names is not None and tuple(feature_names) != stored:
        missing = [n for n in stored if n not in feature_names]
        extra = [n for n in feature_names if n not in stored]
        raise ModelError(
            f'{path} was trained on layout {meta["layout"]!r} ({len(stored)} features); '
            f'the input has {len(feature_names)} features (missing {missing}, extra {extra}'
            f'{", different order" if not missing and not extra else ""})')
    if list(meta['class_names']) != list(CLASS_NAMES):
        raise ModelError(f'{path} predicts classes {meta["class_names"]}, not {CLASS_NAMES}')


def file_sha256(path: Path) -> str:
    """Return the hex SHA-256 of a file's bytes (what ties an export or settings to a model)."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()
