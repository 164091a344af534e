"""
Map-frame input through the fused node process: the same predictions as the core on the messages.

A test-written YAML lane map (three lanes of a straight road at 30 degrees to the map's x axis)
and a scene of eight cars, one changing lanes, replayed as a map-frame tracker at 20 Hz with
+-20 ms jitter (:func:`lc_predictor.road.map_stream.map_stream`). The ``pipeline`` process,
started with ``lane_map_file``, must answer every grid frame with the predictions of the core's
``MapInput`` + ``PipelineStage`` on the same messages; two messages in another frame (their
objects moved 50 m along the road) are warned about, counted in ``/diagnostics`` and have no
effect.
"""

from __future__ import annotations

from dataclasses import replace
import math

from diagnostic_msgs.msg import DiagnosticArray
from lc_predictor.nodes.launcher import NodeProcess
from lc_predictor.nodes.tracker_adapter import WRONG_FRAME
from lc_predictor_msgs.msg import LaneChangePredictionArray, MapObject, MapObjectArray
import numpy as np
import pytest
from rclpy.qos import QoSProfile, ReliabilityPolicy
from ros_helpers import BASE_DOMAIN, RosGraph
import yaml

pytestmark = pytest.mark.ros

HEADING = math.radians(30.0)
WIDTH_M = 3.66
START_S = 100.0  # first stamp of the scene (s)
POPULATION, GENERATIONS = 6, 1  # a small GA keeps the node fast; the core gets the same
PROBABILITY_TOLERANCE = 1e-6  # float32 rounding on the topic (the regression tests' tolerance)


def _point(along: float, left: float) -> list[float]:
    """Return map x, y of a point ``along`` the road and ``left`` of its right edge (m)."""
    return [along * math.cos(HEADING) - left * math.sin(HEADING),
            along * math.sin(HEADING) + left * math.cos(HEADING)]


def _lane_map(path) -> None:
    """Write three lanes, 1200 m, as the README's YAML lane map format."""
    lanes = []
    for k in range(3):  # k = 0 leftmost
        left, right = (3 - k) * WIDTH_M, (2 - k) * WIDTH_M
        lanes.append({'id': k + 1, 'left': [_point(a, left) for a in (0.0, 1200.0)],
                      'right': [_point(a, right) for a in (0.0, 1200.0)],
                      'left_neighbour': k if k else None,
                      'right_neighbour': k + 2 if k < 2 else None})
    path.write_text(yaml.safe_dump({'format': 'lc_predictor.lane_map', 'version': 1,
                                    'frame_id': 'map', 'lanes': lanes}))


def _scene():
    """Return 5 s of eight cars at 10 Hz in the road frame; car 5 moves from lane 2 to 1."""
    from lc_predictor.traffic.trajectories import Trajectories
    t = START_S + 0.1 * np.arange(51)
    rows = []
    for vid, (s0, lane, v) in enumerate([(300, 1, 29.0), (260, 1, 28.0), (220, 1, 28.5),
                                         (290, 2, 26.0), (250, 2, 27.0), (210, 2, 26.5),
                                         (280, 3, 24.0), (240, 3, 25.0)], start=1):
        s = s0 + v * (t - START_S)
        d = np.full(t.size, (lane - 0.5) * WIDTH_M)
        if vid == 5:  # lane change to the left between 1.5 and 4.5 s
            u = np.clip((t - START_S - 1.5) / 3.0, 0.0, 1.0)
            d = d - WIDTH_M * (3 * u**2 - 2 * u**3)
        rows.append((np.full(t.size, vid), s, d, np.full(t.size, v),
                     np.floor(d / WIDTH_M).astype(int) + 1))
    vid, s, d, v, lane = (np.concatenate(c) for c in zip(*rows))
    vd = np.concatenate([np.gradient(d[k:k + t.size], 0.1) for k in range(0, d.size, t.size)])
    n = vid.size
    return Trajectories(vehicle_id=vid, frame=np.round(np.tile(t, 8) / 0.1).astype(int),
                        time_s=np.tile(t, 8), s=s, d=d, v=v, a=np.zeros(n),
                        length=np.full(n, 4.5), width=np.full(n, 1.8), lane=lane, vd=vd)


def _message(stamp: float, objects, frame_id: str = 'map') -> MapObjectArray:
    msg = MapObjectArray()
    msg.header.stamp.sec = int(stamp)
    msg.header.stamp.nanosec = int(round((stamp - int(stamp)) * 1e9))
    msg.header.frame_id = frame_id
    for i in range(len(objects)):
        msg.objects.append(MapObject(
            id=int(objects.ids[i]), is_host=bool(objects.is_host[i]), x=float(objects.x[i]),
            y=float(objects.y[i]), yaw=float(objects.yaw[i]), vx=float(objects.vx[i]),
            vy=float(objects.vy[i]), has_acceleration=bool(objects.has_acceleration[i]),
            ax=float(objects.ax[i]), ay=float(objects.ay[i]), length=float(objects.length[i]),
            width=float(objects.width[i])))
    return msg


def _core_predictions(messages, road) -> dict[tuple[int, int], np.ndarray]:
    """Return {(vehicle, frame): probabilities} of MapInput + PipelineStage on the messages."""
    from lc_predictor.estimation.estimator import EstimatorConfig
    from lc_predictor.model.inference import Predictor
    from lc_predictor.nodes.conversions import map_objects_from_msg, stamp_seconds
    from lc_predictor.road import MapInput
    from lc_predictor.stages import AdapterSettings, EstimatorSettings, PipelineStage
    from lc_predictor.stages.defaults import DEFAULT_MODEL
    from lc_predictor.traffic.tracked_objects import LaneGeometry
    import torch
    torch.set_num_threads(1)
    estimator = EstimatorSettings(replace(EstimatorConfig(), population=POPULATION,
                                          generations=GENERATIONS))
    pipeline = PipelineStage(Predictor.from_checkpoint(DEFAULT_MODEL),
                             AdapterSettings(LaneGeometry(lane_count=3, ramp_lanes=0)),
                             estimator)
    map_input = MapInput(road)
    out = {}
    for msg in messages:
        if msg.header.frame_id != road.frame_id:
            continue
        for time_s, grid in map_input.push(stamp_seconds(msg.header),
                                           map_objects_from_msg(msg)):
            for step in pipeline.step(grid, time_s).outputs:
                p = step.predictor
                out.update({(int(v), p.frame): row for v, row in
                            zip(p.vehicle_ids.tolist(), p.probabilities)})
    return out


def test_fused_node_on_map_frame_input_equals_the_core(tmp_path):
    from lc_predictor.road import load_lane_map, RoadProjection
    from lc_predictor.road.map_stream import map_stream
    map_file = tmp_path / 'lanes.yaml'
    _lane_map(map_file)
    road = RoadProjection(load_lane_map(map_file))
    stream = list(map_stream(_scene(), road, 20.0, jitter_s=0.02, drop=0.0, seed=1))
    messages = [_message(stamp, objects) for stamp, objects in stream]
    for k in (21, 40):  # in another frame and moved 50 m along the road: must not be used
        stamp, objects = stream[k]
        objects = objects.select(np.arange(len(objects)))
        objects.x = objects.x + 50.0 * math.cos(HEADING)
        objects.y = objects.y + 50.0 * math.sin(HEADING)
        messages[k] = _message(stamp, objects, frame_id='odom')
    expected = _core_predictions(messages, road)
    assert len(expected) > 200

    domain = BASE_DOMAIN + 31
    graph = RosGraph(domain)
    received: list[LaneChangePredictionArray] = []
    diagnostics: list[DiagnosticArray] = []
    reliable = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    graph.node.create_subscription(LaneChangePredictionArray, 'lane_change_predictions',
                                   received.append, reliable)
    graph.node.create_subscription(DiagnosticArray, '/diagnostics', diagnostics.append, 10)
    publisher = graph.node.create_publisher(MapObjectArray, 'map_objects', reliable)
    ros_args = ['-p', f'lane_map_file:={map_file}', '-p', 'adapter.lane_count:=3',
                '-p', 'adapter.ramp_lanes:=0', '-p', f'estimator.population:={POPULATION}',
                '-p', f'estimator.generations:={GENERATIONS}',
                '-p', 'qos_overrides./map_objects.subscription.reliability:=reliable',
                '-p', 'qos_overrides./map_objects.subscription.depth:=1000',
                '-p', 'qos_overrides./lane_change_predictions.publisher.depth:=1000']
    try:
        with NodeProcess('pipeline', domain_id=domain, ros_args=ros_args) as node:
            assert graph.spin_until(
                lambda: publisher.get_subscription_count() > 0
                and graph.node.count_publishers('/lane_change_predictions') > 0, 30.0)
            for msg in messages:
                publisher.publish(msg)
                graph.executor.spin_once(timeout_sec=0.0)
            frames = {frame for _, frame in expected}

            def answered() -> set[int]:
                return {round((m.header.stamp.sec + m.header.stamp.nanosec * 1e-9) / 0.1)
                        for m in received}

            def counted() -> bool:
                return any(kv.key == f'dropped: {WRONG_FRAME}' and kv.value == '2'
                           for d in diagnostics for s in d.status for kv in s.values)

            graph.spin_until(lambda: frames <= answered() and counted(), 30.0)
            assert node.stop() == 0
            _, stderr = node.output()
    finally:
        graph.close()
    got = {(p.vehicle_id, round((m.header.stamp.sec + m.header.stamp.nanosec * 1e-9) / 0.1)):
           np.array([p.probability_lane_change_left, p.probability_lane_change_right,
                     p.probability_lane_keep])
           for m in received for p in m.predictions}
    assert 'Traceback' not in stderr
    assert set(got) == set(expected)
    dp = max(np.abs(got[k] - expected[k]).max() for k in expected)
    assert dp <= PROBABILITY_TOLERANCE
    assert "map objects in frame 'odom' dropped" in stderr
    assert counted()


def test_bad_lane_map_file_exits_2_naming_it(tmp_path):
    bad = tmp_path / 'broken.yaml'
    bad.write_text('format: something_else\n')
    process = NodeProcess('tracker_adapter', domain_id=BASE_DOMAIN + 32,
                          ros_args=['-p', f'lane_map_file:={bad}'])
    rc = process.wait(30.0)
    _, stderr = process.output()
    assert rc == 2
    assert f'error: cannot load lane_map_file {bad}' in stderr
    assert 'Traceback' not in stderr


def test_adapter_node_warns_on_a_slow_input_rate_and_counts_it():
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter
    from lc_predictor.nodes.tracker_adapter import INPUT_RATE, TrackerAdapter
    from lc_predictor_msgs.msg import TrackedObject, TrackedObjectArray
    context = Context()
    rclpy.init(context=context, domain_id=BASE_DOMAIN + 33)
    node = TrackerAdapter(context=context, parameter_overrides=[
        Parameter('lane_count', value=3), Parameter('ramp_lanes', value=0)])
    sent = []
    node._publisher.publish = sent.append
    try:
        def feed(rate_hz: float, start_s: float, count: int) -> None:
            for k in range(count):
                stamp = start_s + k / rate_hz
                msg = TrackedObjectArray()
                msg.header.stamp.sec = int(stamp)
                msg.header.stamp.nanosec = int(round((stamp % 1.0) * 1e9))
                msg.objects = [TrackedObject(id=i, s=100.0 + 20.0 * i + 25.0 * stamp, d=1.8,
                                             longitudinal_velocity=25.0, length=4.5, width=1.8,
                                             lane_index=1) for i in range(3)]
                node.objects_callback(msg)

        feed(10.0, 10.0, 30)
        assert not node.diagnostics.noted[INPUT_RATE]
        assert len(sent) == 30 and node.diagnostics.values['input_rate_hz'] == '10.0'
        feed(3.0, 13.0, 9)  # 3 Hz: below the supported 5 Hz
        assert node.diagnostics.noted[INPUT_RATE] > 0
        assert node.diagnostics.values['input_rate_hz'] == '3.0'
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def test_map_frame_bag_round_trip(tmp_path):
    from lc_predictor.bag.convert import MAP_OBJECTS_TOPIC, read_bag, write_map_bag
    from lc_predictor.nodes.conversions import map_objects_from_msg
    from lc_predictor.road import load_lane_map, RoadProjection
    from lc_predictor.road.map_stream import map_stream
    _lane_map(tmp_path / 'lanes.yaml')
    road = RoadProjection(load_lane_map(tmp_path / 'lanes.yaml'))
    stream = list(map_stream(_scene(), road, 12.5, seed=2))
    assert write_map_bag(tmp_path / 'bag', stream, 'map', start_time_ns=10**9) == len(stream)
    read = list(read_bag(tmp_path / 'bag'))
    assert len(read) == len(stream)
    for (topic, ns, msg), (stamp, objects) in zip(read, stream):
        assert topic == MAP_OBJECTS_TOPIC and msg.header.frame_id == 'map'
        assert ns == 10**9 + round(stamp * 1e9)
        back = map_objects_from_msg(msg)
        for name in ('ids', 'x', 'y', 'yaw', 'vx', 'vy', 'ax', 'ay', 'has_acceleration'):
            np.testing.assert_array_equal(getattr(back, name), getattr(objects, name))
        np.testing.assert_allclose(back.length, objects.length, rtol=1e-6)
