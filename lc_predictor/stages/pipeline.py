"""
PipelineStage: the three stages composed, objects in, predictions out (the fused node's core).

One time gate in front of the adapter decides for the whole pipeline; admitted messages go
through the three stages' ``process`` in order, so the inner stages see only gated, in-order
frames. Every intermediate result is returned, for shells that publish them and for tests.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, TYPE_CHECKING

from lc_predictor.stages.adapter import AdapterOutput, AdapterSettings, AdapterStage
from lc_predictor.stages.estimator import EstimatorOutput, EstimatorSettings, EstimatorStage
from lc_predictor.stages.predictor import PredictorOutput, PredictorSettings, PredictorStage
from lc_predictor.stages.time_gate import Admitted, Events, StageResult, TimeGate
from lc_predictor.traffic.tracked_objects import ObjectFrame

if TYPE_CHECKING:
    from lc_predictor.model.inference import Predictor


@dataclass
class PipelineOutput:
    """Everything computed for one admitted tracker message."""

    adapter: AdapterOutput
    estimator: EstimatorOutput | None  # None when the model needs no characteristics
    predictor: PredictorOutput

    @property
    def time_s(self) -> float:
        """Return the message's stamp."""
        return self.adapter.time_s

    @property
    def tag(self) -> Any:
        """Return the tag passed with the message."""
        return self.adapter.tag


class PipelineStage:
    """Adapter, estimator and predictor stages behind one time gate."""

    def __init__(self, predictor: Predictor, adapter: AdapterSettings = AdapterSettings(),
                 estimator: EstimatorSettings = EstimatorSettings(),
                 prediction: PredictorSettings = PredictorSettings(), *,
                 gate: TimeGate | None = None, always_estimate: bool = True) -> None:
        """
        Create the three stages.

        :param predictor: the loaded model.
        :param adapter: lane layout and target selection.
        :param estimator: estimator settings.
        :param prediction: predictor settings.
        :param gate: the time rules for the whole pipeline (a new :class:`TimeGate` by default).
        :param always_estimate: run the estimator even when the model needs no
            characteristics (someone may subscribe to them).
        """
        self.gate = TimeGate() if gate is None else gate
        self.adapter = AdapterStage(adapter, gate=self.gate)
        self.estimator = EstimatorStage(estimator, gate=self.gate)
        self.predictor = PredictorStage(predictor, prediction, gate=self.gate)
        self.always_estimate = always_estimate

    def step(self, objects: ObjectFrame, time_s: float, tag: Any = None) -> StageResult:
        """Gate one tracker message and run every admitted message through the three stages."""
        admitted, events = self.gate.admit(time_s, objects, tag)
        result = StageResult(events=events)
        for message in admitted:
            previous = None
            for adapted in self.adapter.process(message, events):
                first = previous is None
                frame = Admitted(adapted.time_s, adapted.neighbourhoods, message.tag,
                                 restart=message.restart and first,
                                 gap_s=message.gap_s if first else adapted.time_s - previous)
                previous = adapted.time_s
                result.outputs.append(self._estimate_and_predict(adapted, frame, events))
        return result

    def finish(self) -> None:
        """
        Do the frame's work that its outputs do not wait for.

        That is the estimator's pending fit and the LSTM steps of the windows not read yet. A
        node calls it after publishing; skipped, the next step does it first (same results).
        """
        self.predictor.finish()
        self.estimator.finish()

    def _estimate_and_predict(self, adapted: AdapterOutput, frame: Admitted,
                              events: Events) -> PipelineOutput:
        """Run estimator (if needed or wanted) and predictor on one adapted frame."""
        estimated = None
        if self.predictor.needs_characteristics or self.always_estimate:
            estimated = self.estimator.process(frame, events)
            frame.payload = estimated.neighbourhoods
        chars = estimated.characteristics if estimated is not None and \
            self.predictor.needs_characteristics else None
        frame.payload = (frame.payload, chars)
        return PipelineOutput(adapted, estimated, self.predictor.process(frame, events))
