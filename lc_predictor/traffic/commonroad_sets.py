"""
The US-101 CommonRoad sets as the project uses them: each archive pair merged per recording.

``../shared/commonroad`` holds the dev archive and ``dev_extra`` (12 more variant files of dev
recordings); ``../shared/acceptance`` the acceptance archive and its ``extra`` (more variants of
acceptance recordings and two recordings found nowhere else). Variants of one recording share
most vehicles, so the archives of a set are imported together
(:func:`commonroad_import.import_recordings` over both folders de-duplicates the vehicles of a
recording across all its files by trajectory), which keeps dev and acceptance split by
recording. The unsmoothed import is cached in ``.cache/commonroad`` under the archives' sizes
and modification times; the input mode (``'tracker'``: raw positions and a causal lateral
speed; ``'as-recorded'``: centred smoothing) is applied on every load.

The acceptance set is for final figures only: never train, tune or select on it.
"""

from __future__ import annotations

from pathlib import Path

from lc_predictor.shared_data import shared_file
from lc_predictor.traffic import commonroad_import
from lc_predictor.traffic.causal_kinematics import apply_input_mode, DEFAULT_INPUT_MODE

DEV_ARCHIVES = (('commonroad', 'commonroad_us101_dev.tar.xz'),
                ('commonroad', 'commonroad_us101_dev_extra.tar.xz'))
ACCEPTANCE_ARCHIVES = (('acceptance', 'commonroad_us101_acceptance.tar.xz'),
                       ('acceptance', 'commonroad_us101_acceptance_extra.tar.xz'))
_CACHE_VERSION = 1


def load_union(tarballs: list[Path], *, input_mode: str = DEFAULT_INPUT_MODE
               ) -> list[commonroad_import.Recording]:
    """
    Import several scenario archives as one set, merged per recording (cached).

    :param tarballs: ``*.tar.xz`` archives of CommonRoad scenario files.
    :param input_mode: ``'tracker'`` or ``'as-recorded'``.
    :return: recordings sorted by recording number.
    :raises FileNotFoundError: when an archive is missing.
    """
    tarballs = [Path(t) for t in tarballs]
    missing = [str(t) for t in tarballs if not t.is_file()]
    if missing:
        raise FileNotFoundError(f'CommonRoad archives not found: {missing}')
    recordings = commonroad_import.cached_import(
        commonroad_import.import_cache_path(tarballs, f'_union_v{_CACHE_VERSION}'),
        lambda: commonroad_import.import_recordings(
            [commonroad_import.unpack(t) for t in tarballs], smooth=False))
    for rec in recordings:
        rec.trajectories = apply_input_mode(rec.trajectories, input_mode)
    return recordings


def load_dev_union(*, input_mode: str = DEFAULT_INPUT_MODE) -> list[commonroad_import.Recording]:
    """Return the US-101 dev recordings (dev + dev_extra archives merged)."""
    return load_union([shared_file(*parts) for parts in DEV_ARCHIVES], input_mode=input_mode)


def load_acceptance_union(*, input_mode: str = DEFAULT_INPUT_MODE
                          ) -> list[commonroad_import.Recording]:
    """Return the US-101 acceptance recordings (both archives): final figures only."""
    return load_union([shared_file(*parts) for parts in ACCEPTANCE_ARCHIVES],
                      input_mode=input_mode)
