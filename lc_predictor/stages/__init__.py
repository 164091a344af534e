"""
The per-frame core: one plain object per stage (no rclpy), used by nodes, offline and training.

``AdapterStage`` (objects -> neighbourhoods), ``EstimatorStage`` (neighbourhoods ->
characteristics), ``PredictorStage`` (both -> probabilities) and their composition
``PipelineStage``. Each ``step`` returns a :class:`StageResult`: the outputs (in time order,
usually one) and :class:`Events` counting what was dropped and why. The time rules are in
:mod:`lc_predictor.stages.time_gate`, the defaults in :mod:`lc_predictor.stages.defaults`.
"""

from lc_predictor.stages.adapter import (AdapterOutput, AdapterSettings, AdapterStage,
                                         select_targets)
from lc_predictor.stages.characteristics import (align_characteristics, as_arrays,
                                                 from_message_values, to_message_values)
from lc_predictor.stages.estimator import EstimatorOutput, EstimatorSettings, EstimatorStage
from lc_predictor.stages.pipeline import PipelineOutput, PipelineStage
from lc_predictor.stages.predictor import PredictorOutput, PredictorSettings, PredictorStage
from lc_predictor.stages.time_gate import Admitted, Events, frame_of, StageResult, TimeGate

__all__ = ['AdapterOutput', 'AdapterSettings', 'AdapterStage', 'Admitted',
           'align_characteristics', 'as_arrays', 'EstimatorOutput', 'EstimatorSettings',
           'EstimatorStage', 'Events', 'frame_of', 'from_message_values', 'PipelineOutput',
           'PipelineStage', 'PredictorOutput', 'PredictorSettings', 'PredictorStage',
           'select_targets', 'StageResult', 'TimeGate', 'to_message_values']
