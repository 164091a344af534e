"""
Build window datasets from trajectories and NGSIM-format files, through the project pipeline.

Trajectories -> ``build_neighbourhoods`` -> ``lane_change_events`` / ``label_rows`` (labels of
the trajectory rows, matched to the neighbourhood rows by (vehicle, frame)) -> the estimator
node's stage, frame by frame (``stages.estimator.estimate_table``; skipped for sensing-only
layouts) -> windows. NGSIM
``.txt`` files are read by :func:`lc_predictor.traffic.ngsim.read_txt`, which converts feet
to metres; nothing here sees feet. Datasets built from a file are cached on disk under a hash of
the file bytes and every setting (:func:`lc_predictor.model.dataset.cached_dataset`); the key
of every builder also holds the resolved estimator settings (:func:`estimator_key`), the SUMO
scenario (:func:`sumo_dataset_settings`) and a fingerprint of the code that makes the data
(:func:`data_code_version`), so a changed default or algorithm never serves stale windows.

``input_mode`` of the file, SUMO and CommonRoad builders says what the model sees
(:mod:`lc_predictor.traffic.causal_kinematics`): ``'tracker'`` (default: raw positions, reported
speed, causal lateral speed, nothing from later samples) or ``'as-recorded'`` (the loaders' centred
smoothing, for comparison). Labels always come from the lanes and may look ahead.
"""

from __future__ import annotations

from dataclasses import asdict, replace
from functools import lru_cache
import hashlib
from pathlib import Path
from typing import Any

from lc_predictor.model.dataset import (build_windows, cached_dataset, WINDOW_RESTART_STEPS,
                                        WindowDataset)
from lc_predictor.model.features import CHARACTERISTICS, layout_features
from lc_predictor.traffic.causal_kinematics import check_input_mode, DEFAULT_INPUT_MODE
from lc_predictor.traffic.trajectories import Trajectories
import numpy as np
from tqdm import tqdm


PACKAGE_DIR = Path(__file__).resolve().parents[1]
# the code between a recording or a simulation and its windows: every change here can change them
DATA_CODE = ('traffic', 'estimation', 'stages', 'road', 'maneuvers.py', 'model/dataset.py',
             'model/features.py', 'model/online.py', 'model/sources.py')


@lru_cache(maxsize=1)
def data_code_version() -> str:
    """
    Return a hash of the package sources that turn inputs into windows (part of every cache key).

    A cached dataset built by older code (e.g. another estimator random stream or loader) is
    then rebuilt instead of silently reused; editing any of these files invalidates the cache.
    """
    digest = hashlib.sha256()
    for entry in DATA_CODE:
        path = PACKAGE_DIR / entry
        for source in sorted(path.rglob('*.py')) if path.is_dir() else [path]:
            digest.update(source.relative_to(PACKAGE_DIR).as_posix().encode())
            digest.update(source.read_bytes())
    return digest.hexdigest()[:16]


def estimator_key(estimator_config: object | None) -> dict[str, Any]:
    """Return the estimator settings a build really uses (defaults resolved), for a cache key."""
    from lc_predictor.estimation.estimator import EstimatorConfig
    from lc_predictor.stages.estimator import EstimatorSettings
    return asdict(EstimatorSettings(estimator_config or EstimatorConfig()))


def row_lookup(vehicle_id: np.ndarray, frame: np.ndarray, query_vehicle: np.ndarray,
               query_frame: np.ndarray) -> np.ndarray:
    """
    Return the row index of each (vehicle, frame) query in a table, -1 where absent.

    :param vehicle_id: (R,) table vehicles.
    :param frame: (R,) table frames; (vehicle, frame) pairs must be unique.
    :param query_vehicle: (Q,) vehicles to look up.
    :param query_frame: (Q,) frames to look up.
    :return: int64 (Q,) row indices.
    """
    shift = np.int64(1 << 32)
    key = np.asarray(vehicle_id, np.int64) * shift + np.asarray(frame, np.int64)
    order = np.argsort(key, kind='stable')
    sorted_key = key[order]
    query = np.asarray(query_vehicle, np.int64) * shift + np.asarray(query_frame, np.int64)
    if len(key) == 0:
        return np.full(len(query), -1, dtype=np.int64)
    pos = np.minimum(np.searchsorted(sorted_key, query), len(key) - 1)
    return np.where(sorted_key[pos] == query, order[pos], -1).astype(np.int64)


def dataset_from_trajectories(traj: Trajectories, lane_count: int, layout: str, *,
                              horizon_s: float = 3.0, lk_stride: int = 10,
                              estimator_config: object | None = None,
                              description: dict | None = None, progress: bool = True,
                              min_steps: int | None = None,
                              labels: object | None = None,
                              restart_steps: int = WINDOW_RESTART_STEPS) -> WindowDataset:
    """
    Run the pipeline on a trajectory table and cut the labelled windows.

    :param traj: vehicle states (SI).
    :param lane_count: number of mainline lanes.
    :param layout: feature layout name.
    :param horizon_s: label horizon H.
    :param lk_stride: LK subsampling stride in frames.
    :param estimator_config: ``EstimatorConfig`` (default settings when ``None``).
    :param description: provenance recorded with the data.
    :param progress: show the pipeline stages with tqdm.
    :param min_steps: ``None``: full windows only (30 rows or more); else also padded windows
        with at least this many steps of history (what the node predicts on).
    :param labels: per-row ``label``/``time_to_change_s`` aligned with ``traj`` (e.g. a bag's
        ground truth); ``None``: from the lanes (``labels.label_rows``).
    :param restart_steps: the window rule's restart period (that of the model to train or run).
    :return: the dataset.
    """
    from lc_predictor.traffic.labels import label_rows, lane_change_events
    from lc_predictor.traffic.neighbourhood import build_neighbourhoods
    features = layout_features(layout)
    needs_characteristics = any(name in CHARACTERISTICS for name in features)
    stages = tqdm(total=4, desc='dataset', disable=not progress, leave=False)
    stages.set_postfix_str('neighbourhoods')
    nbh = build_neighbourhoods(traj, lane_count)
    stages.update()
    stages.set_postfix_str('labels')
    events = lane_change_events(traj, lane_count=lane_count)
    if labels is None:
        labels = label_rows(traj, events, horizon_s=horizon_s)
    rows = row_lookup(traj.vehicle_id, traj.frame, nbh.ids[:, 0], nbh.frame)
    if (rows < 0).any():
        raise ValueError('neighbourhood rows without a trajectory row')
    stages.update()
    characteristics = None
    if needs_characteristics:
        stages.set_postfix_str('characteristics')
        from lc_predictor.estimation.estimator import EstimatorConfig
        from lc_predictor.stages.estimator import estimate_table, EstimatorSettings
        # the estimator node's stage and defaults (politeness, b_safe, forgetting, time rules)
        characteristics = estimate_table(
            nbh, EstimatorSettings(estimator_config or EstimatorConfig()))
    stages.update()
    stages.set_postfix_str('windows')
    data = build_windows(nbh, characteristics, labels.label[rows],
                         labels.time_to_change_s[rows], features, lk_stride=lk_stride,
                         horizon_s=horizon_s, min_steps=min_steps,
                         restart_steps=restart_steps, description=dict(
                             description or {}, layout=layout, lane_count=lane_count,
                             events=int(len(events.frame))))
    stages.update()
    stages.close()
    return data


def dataset_from_ngsim_txt(path: Path, lane_count: int, layout: str, *,
                           horizon_s: float = 3.0, lk_stride: int = 10,
                           estimator_config: object | None = None,
                           progress: bool = True,
                           input_mode: str = DEFAULT_INPUT_MODE) -> WindowDataset:
    """
    Build (or load from the cache) the dataset of an NGSIM-format ``.txt`` file.

    :param path: the file (real NGSIM or the SUMO export).
    :param lane_count: number of mainline lanes.
    :param layout: feature layout name.
    :param horizon_s: label horizon H.
    :param lk_stride: LK subsampling stride in frames.
    :param estimator_config: ``EstimatorConfig`` (a dataclass; part of the cache key).
    :param progress: show progress.
    :param input_mode: ``'tracker'`` or ``'as-recorded'`` (part of the cache key).
    :return: the dataset.
    """
    from lc_predictor.traffic.ngsim import read_txt
    settings = {'kind': 'ngsim_txt', 'lane_count': lane_count, 'layout': layout,
                'horizon_s': horizon_s, 'lk_stride': lk_stride,
                'restart_steps': WINDOW_RESTART_STEPS,
                'estimator': estimator_key(estimator_config),
                'features': list(layout_features(layout)),
                'input_mode': check_input_mode(input_mode), 'code': data_code_version()}

    def build() -> WindowDataset:
        return dataset_from_trajectories(
            read_txt(path, input_mode=input_mode), lane_count, layout, horizon_s=horizon_s,
            lk_stride=lk_stride, estimator_config=estimator_config, progress=progress,
            description={'source': str(Path(path).name), 'input_mode': input_mode},
            restart_steps=settings['restart_steps'])

    return cached_dataset(Path(path), settings, build)


SUMO_VEHICLE_ID_STRIDE = 1_000_000  # vehicle ids of SUMO run ``seed`` are offset by seed * this


def sumo_scenario(minutes: float, seed: int, scenario: object | None = None) -> Any:
    """Return ``scenario`` (default ``ScenarioConfig()``) with the run's minutes and seed."""
    from lc_predictor.traffic.sumo_scenario import ScenarioConfig
    return replace(scenario or ScenarioConfig(), minutes=float(minutes), seed=int(seed))


def sumo_dataset_settings(minutes: float, seed: int, layout: str, *, horizon_s: float = 3.0,
                          lk_stride: int = 10, estimator_config: object | None = None,
                          input_mode: str = DEFAULT_INPUT_MODE,
                          scenario: object | None = None) -> dict[str, Any]:
    """
    Return the cache settings of one SUMO dataset: every input that changes its windows.

    The whole scenario (lateral model, demand, driver parameters, ...), the resolved estimator
    settings, the input mode, the layout and window settings, the SUMO version and the code
    fingerprint (:func:`data_code_version`).
    """
    from importlib import metadata

    from lc_predictor.traffic.ngsim import I80_LANE_COUNT
    try:
        sumo_version = metadata.version('eclipse-sumo')
    except metadata.PackageNotFoundError:  # a system SUMO: its version is not read here
        sumo_version = 'unknown'
    return {'kind': 'sumo', 'minutes': float(minutes), 'seed': int(seed),
            'scenario': asdict(sumo_scenario(minutes, seed, scenario)),
            'lane_count': I80_LANE_COUNT, 'layout': layout, 'horizon_s': horizon_s,
            'lk_stride': lk_stride, 'restart_steps': WINDOW_RESTART_STEPS,
            'estimator': estimator_key(estimator_config), 'id_stride': SUMO_VEHICLE_ID_STRIDE,
            'features': list(layout_features(layout)),
            'input_mode': check_input_mode(input_mode), 'sumo': sumo_version,
            'code': data_code_version()}


def dataset_from_sumo(minutes: float, seed: int, layout: str, *, horizon_s: float = 3.0,
                      lk_stride: int = 10, estimator_config: object | None = None,
                      progress: bool = True, input_mode: str = DEFAULT_INPUT_MODE,
                      scenario: object | None = None) -> WindowDataset:
    """
    Simulate one seeded SUMO run and build (or load from the cache) its dataset.

    The run goes SUMO -> NGSIM export -> :func:`lc_predictor.traffic.ngsim.read_txt`
    (:func:`lc_predictor.traffic.traffic_bag.simulated_traffic`), so it is read like real NGSIM
    data. Vehicle ids are offset by ``seed * SUMO_VEHICLE_ID_STRIDE`` so that runs of several
    seeds can be concatenated without two vehicles sharing an id. The cache key is
    :func:`sumo_dataset_settings`; a hit skips the simulation.

    :param minutes: simulated minutes.
    :param seed: SUMO scenario seed.
    :param layout: feature layout name.
    :param horizon_s: label horizon H.
    :param lk_stride: LK subsampling stride in frames.
    :param estimator_config: ``EstimatorConfig`` (default settings when ``None``).
    :param progress: show progress.
    :param input_mode: ``'tracker'`` or ``'as-recorded'`` (part of the cache key).
    :param scenario: ``ScenarioConfig`` (default ``ScenarioConfig()``; its minutes and seed are
        replaced by ``minutes`` and ``seed``; part of the cache key).
    :return: the dataset.
    """
    from lc_predictor.traffic.ngsim import I80_LANE_COUNT
    settings = sumo_dataset_settings(minutes, seed, layout, horizon_s=horizon_s,
                                     lk_stride=lk_stride, estimator_config=estimator_config,
                                     input_mode=input_mode, scenario=scenario)

    def build() -> WindowDataset:
        data = dataset_from_trajectories(
            sumo_traffic(minutes, seed, input_mode, scenario), I80_LANE_COUNT, layout,
            horizon_s=horizon_s, lk_stride=lk_stride, estimator_config=estimator_config,
            restart_steps=settings['restart_steps'], progress=progress, description={
                'source': 'sumo', 'minutes': float(minutes), 'seed': int(seed),
                'input_mode': input_mode,
                'lateral_model': settings['scenario']['lateral_model']})
        data.vehicle_id = data.vehicle_id + int(seed) * SUMO_VEHICLE_ID_STRIDE
        return data

    return cached_dataset(None, settings, build)


def sumo_traffic(minutes: float, seed: int, input_mode: str = DEFAULT_INPUT_MODE,
                 scenario: object | None = None) -> Trajectories:
    """
    Run the SUMO scenario; return its traffic read back from the NGSIM export in ``input_mode``.

    As :func:`lc_predictor.traffic.traffic_bag.simulated_traffic` (which always smooths), with
    the input mode applied by the NGSIM loader; ``scenario`` as in :func:`dataset_from_sumo`.
    """
    import tempfile

    from lc_predictor.traffic.ngsim import read_txt
    from lc_predictor.traffic.sumo_sim import export, simulate
    result = simulate(sumo_scenario(minutes, seed, scenario))
    with tempfile.TemporaryDirectory(prefix='lc_sumo_export_') as tmp:
        paths = export(result, Path(tmp))
        return read_txt(paths['trajectories'], input_mode=input_mode)


RECORDING_VEHICLE_ID_STRIDE = 1_000_000  # vehicle ids of recording k are offset by k * this


def dataset_from_recordings(recordings: list, layout: str, *, horizon_s: float = 3.0,
                            lk_stride: int = 1, min_steps: int = 10,
                            progress: bool = True,
                            restart_steps: int = WINDOW_RESTART_STEPS) -> WindowDataset:
    """
    Build one dataset of short recordings (CommonRoad), with padded windows like the node.

    Every recording runs through the pipeline with its own lane count; windows need only
    ``min_steps`` frames of history (the node's ``min_history_steps``), shorter-than-30-step
    windows are padded and carry their ``history_length``. Vehicle ids of recording ``k`` are
    offset by ``k * RECORDING_VEHICLE_ID_STRIDE``; the estimator uses the node's settings.

    :param recordings: ``commonroad_import.Recording`` items (``trajectories``, ``lane_count``),
        loaded in the wanted input mode (e.g. ``load_dev_set(input_mode='tracker')``, or
        :func:`dataset_from_commonroad`).
    :param layout: feature layout name.
    :param horizon_s: label horizon H.
    :param lk_stride: LK subsampling stride in frames (1 keeps every window).
    :param min_steps: fewest steps of history per window.
    :param progress: show progress.
    :return: the concatenated dataset.
    """
    parts = []
    for k, rec in enumerate(tqdm(recordings, desc='recordings', disable=not progress,
                                 leave=False)):
        data = dataset_from_trajectories(
            rec.trajectories, rec.lane_count, layout, horizon_s=horizon_s, lk_stride=lk_stride,
            progress=False, min_steps=min_steps, description={'recording': rec.name},
            restart_steps=restart_steps)
        data.vehicle_id = data.vehicle_id + k * RECORDING_VEHICLE_ID_STRIDE
        if len(data):
            parts.append(data)
    return WindowDataset.concatenate(parts)


def dataset_from_commonroad(source: str | Path, layout: str, *,
                            input_mode: str = DEFAULT_INPUT_MODE, horizon_s: float = 3.0,
                            lk_stride: int = 1, min_steps: int = 10,
                            progress: bool = True) -> WindowDataset:
    """
    Load a CommonRoad scenario tarball in ``input_mode`` and build its recordings' dataset.

    :param source: ``'dev'`` (``commonroad_import.load_dev_set``) or the path of a
        ``*.tar.xz`` of scenario files (``load_tarball``); acceptance is for final figures only.
    :param layout: feature layout name.
    :param input_mode: ``'tracker'`` or ``'as-recorded'``.
    :param horizon_s: label horizon H.
    :param lk_stride: LK subsampling stride in frames.
    :param min_steps: fewest steps of history per window.
    :param progress: show progress.
    :return: the dataset (:func:`dataset_from_recordings`).
    """
    from lc_predictor.traffic.commonroad_import import load_dev_set, load_tarball
    check_input_mode(input_mode)
    recordings = load_dev_set(input_mode=input_mode) if str(source) == 'dev' else \
        load_tarball(source, input_mode=input_mode)
    return dataset_from_recordings(recordings, layout, horizon_s=horizon_s,
                                   lk_stride=lk_stride, min_steps=min_steps, progress=progress)
