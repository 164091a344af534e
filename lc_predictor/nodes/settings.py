"""
The stages' settings as ROS parameters, declared once here for the separate and the fused nodes.

Each function declares the parameters of one stage (read-only, with ranges) under an optional
prefix (the fused node uses ``adapter.``, ``estimator.``, ``predictor.``) and returns the stage's
settings object. Defaults come from :mod:`lc_predictor.stages.defaults` and ``EstimatorConfig``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

from lc_predictor.estimation.estimator import EstimatorConfig
from lc_predictor.model.alarm import AlarmSettingsError, load_alarm_settings
from lc_predictor.model.inference import Predictor
from lc_predictor.model.loaded import ModelError
from lc_predictor.nodes.common import (bool_param, choice_param, float_param, int_param,
                                       string_param)
from lc_predictor.road import load_lane_map, RoadProjection
from lc_predictor.stages import AdapterSettings, EstimatorSettings, PredictorSettings
from lc_predictor.stages import defaults
from lc_predictor.stages.adapter import TARGET_SELECTIONS
from lc_predictor.traffic.tracked_objects import LaneGeometry
from rclpy.node import Node

MARKER_RATE_HZ = 2.0  # markers are for people: a few per second are enough


def declare_adapter(node: Node, prefix: str = '') -> AdapterSettings:
    """Declare the tracker adapter's parameters and return its settings."""
    geometry = LaneGeometry(
        lane_count=int_param(node, f'{prefix}lane_count', defaults.LANE_COUNT, 1, 20,
                             'mainline lanes, 1 = leftmost'),
        lane_width_m=float_param(node, f'{prefix}lane_width_m', defaults.LANE_WIDTH_M, 1.5, 6.0,
                                 'lane width used to derive lanes from d (m)'),
        ramp_lanes=int_param(node, f'{prefix}ramp_lanes', defaults.RAMP_LANES, 0, 2,
                             'extra lanes right of the mainline (on-ramp)'))
    return AdapterSettings(
        geometry,
        choice_param(node, f'{prefix}target_selection', 'all', TARGET_SELECTIONS,
                     'which vehicles get a neighbourhood'),
        float_param(node, f'{prefix}target_range_m', defaults.TARGET_RANGE_M, 1.0, 2000.0,
                    'with host_range: targets within this distance of the host (m)'),
        causal_rates=bool_param(node, f'{prefix}estimate_missing_rates', True,
                                'objects without lateral speed / acceleration get the causal '
                                'estimate of their track (else 0)'))


@dataclass(frozen=True)
class InputSettings:
    """How a node takes tracker input: the lane map of map-frame input, the resampling."""

    lane_map_file: str = ''  # '' = road-frame input only
    road: RoadProjection | None = None  # the lane map's projection, when a file is named
    resample: bool = True  # bring any input rate to the 0.1 s grid by the stamps


def declare_input(node: Node, lane_width_m: float, prefix: str = '') -> InputSettings:
    """
    Declare the input parameters, load the lane map if one is named, and return the settings.

    :param node: declares the parameters and logs the map loaded.
    :param lane_width_m: the adapter's lane width (d of projected objects is in these units).
    :param prefix: of the parameter names.
    :raises ValueError: for a lane map file that is missing or invalid (naming the file).
    """
    path = string_param(node, f'{prefix}lane_map_file', '',
                        'lane map (CommonRoad .xml or lane map .yaml) of map-frame input on '
                        'map_objects; empty: road-frame input only')
    resample = bool_param(node, f'{prefix}resample_input', True,
                          'bring tracker input of any rate (5-30 Hz) to the 0.1 s grid by the '
                          'stamps (false: one frame per message, 10 Hz expected)')
    if not path:
        return InputSettings(resample=resample)
    try:
        road = RoadProjection(load_lane_map(path), lane_width_m)
    except (ValueError, OSError, SyntaxError) as err:  # LaneMapError, unreadable, bad XML
        raise ValueError(f'cannot load lane_map_file {path}: {err}') from err
    node.get_logger().info(f'lane map {Path(path).name}: {len(road.columns)} lane columns, '
                           f'frame {road.frame_id!r}')
    return InputSettings(path, road, resample)


def declare_estimator(node: Node, prefix: str = '') -> EstimatorSettings:
    """Declare the estimator's parameters and return its settings (ValueError if invalid)."""
    base = EstimatorConfig()
    config = EstimatorConfig(
        window_steps=int_param(node, f'{prefix}window_steps', base.window_steps, 5, 100,
                               'steps of history per estimate (0.1 s each)'),
        population=int_param(node, f'{prefix}population', base.population, 4, 500,
                             'GA population per vehicle'),
        generations=int_param(node, f'{prefix}generations', base.generations, 0, 100,
                              'GA generations per cycle (warm-started)'),
        seed=int_param(node, f'{prefix}seed', defaults.SEED, 0, 2**31 - 1,
                       'random seed of the GA'),
        use_clustering=bool_param(node, f'{prefix}use_clustering', True,
                                  'eTS-guided GA bounds (the paper)'),
        refit_period=int_param(node, f'{prefix}refit_period', base.refit_period, 1, 10,
                               'cycles between fits of a vehicle (it holds its estimate in '
                               'between; 1 = every cycle; below window_steps)'),
        regime_steps=int_param(node, f'{prefix}regime_steps', base.regime_steps, 0, 10,
                               "newest steps that must all miss a vehicle's estimate for its "
                               'window to start there (a change of driving style); 0 = off'))
    return EstimatorSettings(
        config,
        politeness=float_param(node, f'{prefix}politeness', defaults.POLITENESS, 0.0, 1.0,
                               'MOBIL politeness p'),
        b_safe_mps2=float_param(node, f'{prefix}b_safe_mps2', defaults.B_SAFE_MPS2, 0.5, 9.0,
                                'MOBIL safe deceleration of the new follower (m/s^2)'),
        forget_after_s=float_param(node, f'{prefix}forget_after_s', defaults.ESTIMATOR_FORGET_S,
                                   0.1, 600.0, 'drop a vehicle unseen for this long (s)'),
        reset_after_gap_s=float_param(node, f'{prefix}reset_after_gap_s',
                                      defaults.RESET_AFTER_GAP_S, 0.5, 3600.0,
                                      'restart all state after a confirmed jump in time (s)'))


def declare_predictor(node: Node, prefix: str = '') -> tuple[Predictor, PredictorSettings]:
    """
    Declare the predictor's parameters, load its model and return it with the settings.

    :raises ValueError: for a missing or unreadable checkpoint (naming the file).
    """
    model_path = string_param(node, f'{prefix}model_path', '',
                              'checkpoint (.pt; its .npz export beside it runs without torch); '
                              'empty: the model shipped with the package')
    settings = PredictorSettings(
        min_history_steps=int_param(node, f'{prefix}min_history_steps',
                                    defaults.MIN_HISTORY_STEPS, 1, 30,
                                    'steps of history before a target is predicted'),
        forget_after_s=float_param(node, f'{prefix}forget_after_s', defaults.PREDICTOR_FORGET_S,
                                   0.1, 600.0, 'drop a vehicle unseen for this long (s)'),
        max_pending_frames=int_param(node, f'{prefix}max_pending_frames',
                                     defaults.MAX_PENDING_FRAMES, 1, 1000,
                                     'frames waiting for their characteristics'),
        predict_without_characteristics=bool_param(
            node, f'{prefix}predict_without_characteristics', False,
            'predict frames whose characteristics never came (characteristics_valid=false)'))
    use_alarm = bool_param(node, f'{prefix}alarm_decision', False,
                           'publish as maneuver the causal alarm decision stored beside the '
                           'model (<model>.alarm.json: few false alarms, late warnings); '
                           'false or no file: the argmax')
    threads = int_param(node, f'{prefix}torch_threads', 1, 1, 64,
                        'threads of the LSTM inference (BLAS for the .npz, torch for the .pt)')
    path = Path(model_path) if model_path else defaults.DEFAULT_MODEL
    try:
        predictor = Predictor.from_checkpoint(path)
    except (ModelError, OSError) as err:
        raise ValueError(f'cannot load model_path {path}: {err}') from err
    decision = 'argmax (alarm_decision false)'
    if use_alarm:
        try:
            alarm, decision = load_alarm_settings(path)
        except AlarmSettingsError as err:
            raise ValueError(f'cannot load the alarm settings of {path}: {err}') from err
        settings = replace(settings, alarm=alarm)
    # the default of one thread per core spin-waits when the machine is busy: measured 436 ms
    # (torch) and 464 ms (numpy) against 6.5 and 13 ms for 100 windows on 2 loaded cores
    predictor.set_threads(threads)
    node.get_logger().info(f'model {path.name} ({predictor.backend}): layout '
                           f'{predictor.loaded.layout}, {len(predictor.feature_names)} features, '
                           f'{predictor.steps} steps; maneuver: {decision}')
    return predictor, settings


def declare_marker_rate(node: Node, prefix: str = '') -> float:
    """Declare the marker rate (Hz, 0 = never) and return it."""
    return float_param(node, f'{prefix}marker_rate_hz', MARKER_RATE_HZ, 0.0, 100.0,
                       'lane_change_markers per second at most (0 = none), when subscribed')
