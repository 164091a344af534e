"""
tracker_adapter: tracked objects -> seven-vehicle neighbourhoods, every frame.

Subscribes ``tracked_objects`` (TrackedObjectArray, road frame) and, when ``lane_map_file``
names a lane map, ``map_objects`` (MapObjectArray in the lane map's frame, projected onto the
road), both best-effort sensor QoS. With ``resample_input`` (default) messages of any rate are
brought to the 0.1 s grid by their stamps (:class:`lc_predictor.road.GridResampler` as the
stage's resampler); the neighbourhoods of every grid frame are published on ``neighbourhoods``
(NeighbourhoodArray) stamped with the grid time. The work is
:class:`lc_predictor.stages.AdapterStage`; this node converts messages, calls it, publishes, and
reports what it dropped (throttled log, ``/diagnostics``).
"""

from __future__ import annotations

from collections.abc import Callable
import copy
import time

from lc_predictor.nodes.common import (from_msg, NodeDiagnostics, ns_to_stamp, OUTPUT_QOS,
                                       overridable, run_node, SENSOR_QOS, stamp_to_ns,
                                       warn_events, warn_throttled)
from lc_predictor.nodes.conversions import (header_and_objects, map_objects_from_msg,
                                            neighbourhoods_to_msg, stamp_seconds)
from lc_predictor.nodes.settings import declare_adapter, declare_input, InputSettings
from lc_predictor.road import ConversionReport, GridResampler, ResamplerConfig, ResampleReport
from lc_predictor.road import to_object_frame
from lc_predictor.stages import AdapterStage, Events
from lc_predictor.stages.defaults import FRAME_PERIOD_S
from lc_predictor.stages.time_gate import frame_of
from lc_predictor.traffic.tracked_objects import ObjectFrame
from lc_predictor_msgs.msg import MapObjectArray, NeighbourhoodArray, TrackedObjectArray
from rclpy.node import Node
from std_msgs.msg import Header

WRONG_FRAME = 'map objects: frame_id is not the lane map frame'
INPUT_RATE = 'input rate outside the supported range'
_FRAME_NS = int(round(FRAME_PERIOD_S * 1e9))
# a node's step: (objects, input header, callback start (perf_counter s), events so far)
Run = Callable[[ObjectFrame, Header, float, Events], None]
_COUNTS = ('interpolated', 'extrapolated', 'not_reached', 'resets', 'objects_ignored')


def frame_header(time_s: float, header: Header) -> Header:
    """
    Return the header of an output frame: the input's, or the grid time's when resampled.

    A resampled frame is stamped with its grid time (integer nanoseconds, exact), so that
    separate nodes pair frames by stamp and a planner knows which instant a frame describes.
    """
    if time_s == stamp_seconds(header):
        return header
    return Header(stamp=ns_to_stamp(frame_of(time_s) * _FRAME_NS), frame_id=header.frame_id)


class TrackerInput:
    """
    What the adapter nodes put in front of their stage: map-frame input and resampler counts.

    Map-frame messages are checked against the lane map's frame and projected onto the road
    (:func:`lc_predictor.road.to_object_frame`); the stage's resampler then treats them like
    road-frame messages. :meth:`account` turns what the resampler counted since the last call
    into events for the log and ``/diagnostics`` and warns when the input rate leaves 5-30 Hz.
    """

    def __init__(self, node: Node, diagnostics: NodeDiagnostics, settings: InputSettings,
                 lane_width_m: float) -> None:
        """
        Create the resampler (with ``settings.resample``) and the projection counts.

        :param node: logs the throttled warnings.
        :param diagnostics: counts dropped messages and shows the input's figures.
        :param settings: lane map and resampling.
        :param lane_width_m: the adapter's lane width (an interpolated d gives the lane).
        """
        self._node = node
        self._diagnostics = diagnostics
        self.road = settings.road
        self.resampler = (GridResampler(ResamplerConfig(lane_width_m=lane_width_m))
                          if settings.resample else None)
        self.conversion = ConversionReport()
        self._seen = ResampleReport()

    def stamp_s(self, header: Header) -> float:
        """
        Return a message's stamp in seconds for the stage.

        Resampled, a stamp on the grid (a whole number of periods in nanoseconds) becomes the
        grid time the resampler computes (k x period), so that a stream on the grid passes
        through unchanged (measured: bit-identical predictions on the bundled bag, 0.0016 off
        with the stamp's own rounding).
        """
        ns = stamp_to_ns(header.stamp)
        if self.resampler is not None and ns % _FRAME_NS == 0:
            return (ns // _FRAME_NS) * self.resampler.config.period_s
        return stamp_seconds(header)

    def project(self, msg: MapObjectArray, events: Events) -> ObjectFrame | None:
        """
        Return a map-frame message's objects in the road frame; None if it cannot be used.

        :param msg: the received message.
        :param events: counts a message in the wrong frame and the objects off the road.
        """
        if msg.header.frame_id != self.road.frame_id:
            warn_throttled(self._node, WRONG_FRAME,
                           f'map objects in frame {msg.header.frame_id!r} dropped: the lane map '
                           f'is in {self.road.frame_id!r}')
            events.drop(WRONG_FRAME)
            return None
        objects = from_msg(self._node, self._diagnostics, map_objects_from_msg, msg,
                           'map objects')
        if objects is None:
            return None
        frame, report = to_object_frame(objects, self.road)
        self.conversion.merge(report)
        for reason, count in report.dropped.items():
            events.drop(f'map objects: {reason}', count)
        return frame

    def on_objects(self, msg: TrackedObjectArray | bytes, run: Run) -> None:
        """Convert a road-frame message (serialized: a raw subscription's) and ``run`` it."""
        start = time.perf_counter()
        converted = from_msg(self._node, self._diagnostics, header_and_objects, msg, 'tracker')
        if converted is not None:
            header, objects = converted
            run(objects, header, start, Events())

    def on_map_objects(self, msg: MapObjectArray, run: Run) -> None:
        """Project a map-frame message onto the road and hand it to the node's ``run``."""
        start = time.perf_counter()
        events = Events()
        objects = self.project(msg, events)
        if objects is None:
            warn_events(self._node, self._node.get_name(), events)
            self._diagnostics.count(events)
            return
        run(objects, msg.header, start, events)

    def account(self, events: Events) -> Events:
        """
        Add what the resampler dropped and noted since the last call; warn on the rate.

        :param events: of this cycle (gate and stage), updated in place and returned.
        """
        if self.resampler is None:
            return events
        report = self.resampler.report
        for reason, count in report.dropped.items():
            events.drop(f'input messages: {reason}', count - self._seen.dropped.get(reason, 0))
        events.drop('input objects: non-finite or repeated id',
                    report.objects_ignored - self._seen.objects_ignored)
        events.note('input: stamps jumped (grid restarted)', report.resets - self._seen.resets)
        if not report.rate_ok:
            events.note(INPUT_RATE)
            config = self.resampler.config
            warn_throttled(self._node, INPUT_RATE,
                           f'input at {report.rate_hz:.1f} Hz, outside the supported '
                           f'{config.min_rate_hz:g}-{config.max_rate_hz:g} Hz')
        self._seen = copy.deepcopy(report)
        self._diagnostics.values.update(
            input_rate_hz=f'{report.rate_hz:.1f}', input_messages=report.messages,
            grid_frames=report.frames, **{f'input_{name}': getattr(report, name)
                                          for name in _COUNTS})
        return events


class TrackerAdapter(Node):
    """Turn each tracker message into the neighbourhoods of its targets."""

    def __init__(self, **kwargs) -> None:
        """Declare the parameters, create the stage and the topics."""
        super().__init__('tracker_adapter', **kwargs)
        settings = declare_adapter(self)
        inputs = declare_input(self, settings.geometry.lane_width_m)
        self.diagnostics = NodeDiagnostics(self, 'tracker_adapter')
        self.input = TrackerInput(self, self.diagnostics, inputs, settings.geometry.lane_width_m)
        self.stage = AdapterStage(settings, resampler=self.input.resampler)
        self._publisher = self.create_publisher(NeighbourhoodArray, 'neighbourhoods',
                                                OUTPUT_QOS, qos_overriding_options=overridable())
        self._subscription = self.create_subscription(  # raw: read into arrays directly
            TrackedObjectArray, 'tracked_objects', self.objects_callback, SENSOR_QOS,
            qos_overriding_options=overridable(), raw=True)
        if inputs.road is not None:
            self._map_subscription = self.create_subscription(
                MapObjectArray, 'map_objects', self.map_objects_callback, SENSOR_QOS,
                qos_overriding_options=overridable())
        geometry = settings.geometry
        self.get_logger().info(
            f'lanes={geometry.lane_count}+{geometry.ramp_lanes} '
            f'width={geometry.lane_width_m} m, targets={settings.target_selection}, '
            f'resample_input={inputs.resample}')

    def objects_callback(self, msg: TrackedObjectArray | bytes) -> None:
        """Convert a road-frame message (or its serialized form) and adapt it."""
        self.input.on_objects(msg, self._adapt)

    def map_objects_callback(self, msg: MapObjectArray) -> None:
        """Project a map-frame message onto the road and adapt it."""
        self.input.on_map_objects(msg, self._adapt)

    def _adapt(self, objects: ObjectFrame, header: Header, start: float, events: Events) -> None:
        """Run the stage and publish the neighbourhoods of every frame it completed."""
        result = self.stage.step(objects, self.input.stamp_s(header), header)
        for out in result.outputs:
            self._publisher.publish(neighbourhoods_to_msg(out.neighbourhoods,
                                                          frame_header(out.time_s, out.tag)))
        self.input.account(events.merge(result.events))
        warn_events(self, 'tracker_adapter', events)
        self.diagnostics.cycle(time.perf_counter() - start, events)


def main(args: list[str] | None = None) -> int:
    """Run the tracker adapter until Ctrl-C."""
    return run_node(TrackerAdapter, args)


if __name__ == '__main__':
    raise SystemExit(main())
