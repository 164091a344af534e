"""
Micro-benchmark of the message conversions of ``lc_predictor/nodes/conversions.py``.

For N targets (default 100) times each conversion function and the rclpy (de)serialisation of the
message it builds or reads (what the DDS layer does on every publish and take), median and p99 of
``--repeat`` calls, in microseconds. Synthetic data: N vehicles spread over 6 lanes, every slot
of every neighbourhood present.

    source tools/env.sh && python tools/bench_conversions.py [--targets 100 400] [--repeat 200]
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Callable

from lc_predictor.nodes import conversions as conv
from lc_predictor.traffic.neighbourhood import Neighbourhoods, NUM_SLOTS
from lc_predictor_msgs.msg import LaneChangePrediction, TrackedObject, TrackedObjectArray
import numpy as np
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import Header


def synthetic_neighbourhoods(n: int, seed: int = 0) -> Neighbourhoods:
    """Return n targets with all seven slots present and plausible values."""
    rng = np.random.default_rng(seed)
    shape = (n, NUM_SLOTS)
    return Neighbourhoods(
        frame=np.full(n, 10, dtype=np.int64), time_s=np.full(n, 1.0),
        ids=rng.integers(1, 10_000, shape), present=np.ones(shape, dtype=bool),
        s=rng.uniform(0, 1000, shape), v=rng.uniform(20, 30, shape),
        a=rng.normal(0, 1, shape), lane=rng.integers(1, 7, shape),
        length=np.full(shape, 4.5), lateral_offset=rng.normal(0, 0.3, shape),
        vd=rng.normal(0, 0.2, shape), left_lane_exists=rng.random(n) < 0.8,
        right_lane_exists=rng.random(n) < 0.8)


def synthetic_characteristics(n: int, seed: int = 0) -> dict[str, np.ndarray]:
    """Return characteristic columns for n vehicles (keys: CHARACTERISTIC_FIELDS)."""
    rng = np.random.default_rng(seed)
    values = {}
    for name in conv.CHARACTERISTIC_FIELDS:
        if name in conv._BOOL_FIELDS:
            values[name] = rng.random(n) < 0.5
        elif conv._FIELD_TYPES[name] in conv._TYPE_RANGES:
            values[name] = rng.integers(0, 30, n)
        else:
            values[name] = rng.normal(1.0, 0.5, n)
    return values


def objects_message(n: int, seed: int = 0) -> TrackedObjectArray:
    """Return a tracker message of n objects."""
    rng = np.random.default_rng(seed)
    msg = TrackedObjectArray()
    msg.objects = [TrackedObject(id=i + 1, s=float(rng.uniform(0, 1000)),
                                 d=float(rng.uniform(0, 20)), longitudinal_velocity=25.0,
                                 has_lateral_velocity=True, lateral_velocity=0.1, length=4.5,
                                 width=1.8, lane_index=0)
                   for i in range(n)]
    return msg


def timed(call: Callable[[], object], repeat: int) -> tuple[float, float]:
    """Return median and p99 of call() in microseconds."""
    call()
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        call()
        times.append((time.perf_counter() - start) * 1e6)
    return float(np.median(times)), float(np.percentile(times, 99))


def bench(n: int, repeat: int) -> list[tuple[str, float, float]]:
    """Return (name, median us, p99 us) of every conversion for n targets."""
    header = Header(frame_id='road')
    nbh = synthetic_neighbourhoods(n)
    ids = nbh.target_id
    values = synthetic_characteristics(n)
    probabilities = np.random.default_rng(0).dirichlet(np.ones(3), n)
    history = np.full(n, 30)
    valid = np.ones(n, dtype=bool)
    nbh_msg = conv.neighbourhoods_to_msg(nbh, header)
    char_msg = conv.characteristics_to_msg(ids, values, header)
    pred_msg = conv.predictions_to_msg(ids, probabilities, history, valid, header)
    obj_msg = objects_message(n)
    entries: list[LaneChangePrediction] = []
    types = {'nbh': type(nbh_msg), 'char': type(char_msg), 'pred': type(pred_msg),
             'obj': type(obj_msg)}
    raw = {'nbh': serialize_message(nbh_msg), 'char': serialize_message(char_msg),
           'pred': serialize_message(pred_msg), 'obj': serialize_message(obj_msg)}
    cases = [
        ('objects_from_msg', lambda: conv.objects_from_msg(obj_msg)),
        ('neighbourhoods_to_msg', lambda: conv.neighbourhoods_to_msg(nbh, header)),
        ('neighbourhoods_from_msg', lambda: conv.neighbourhoods_from_msg(nbh_msg)),
        ('characteristics_to_msg', lambda: conv.characteristics_to_msg(ids, values, header)),
        ('characteristics_from_msg', lambda: conv.characteristics_from_msg(char_msg)),
        ('objects_from_serialized (nodes, raw)', lambda: conv.objects_from_serialized(raw['obj'])),
        ('predictions_to_msg',
         lambda: conv.predictions_to_msg(ids, probabilities, history, valid, header)),
        ('predictions_to_msg, reused entries (nodes)',
         lambda: conv.predictions_to_msg(ids, probabilities, history, valid, header,
                                         reuse=entries)),
        ('serialize NeighbourhoodArray', lambda: serialize_message(nbh_msg)),
        ('deserialize NeighbourhoodArray', lambda: deserialize_message(raw['nbh'], types['nbh'])),
        ('serialize DrivingCharacteristicsArray', lambda: serialize_message(char_msg)),
        ('deserialize DrivingCharacteristicsArray',
         lambda: deserialize_message(raw['char'], types['char'])),
        ('serialize LaneChangePredictionArray', lambda: serialize_message(pred_msg)),
        ('deserialize TrackedObjectArray', lambda: deserialize_message(raw['obj'], types['obj'])),
    ]
    return [(name, *timed(call, repeat)) for name, call in cases]


def main(argv: list[str] | None = None) -> int:
    """Print the table."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('--targets', type=int, nargs='+', default=[100])
    parser.add_argument('--repeat', type=int, default=200)
    args = parser.parse_args(argv)
    for n in args.targets:
        rows = bench(n, args.repeat)
        print(f'{n} targets, {args.repeat} calls each (microseconds)')
        print(f"{'conversion':42s}{'median':>10s}{'p99':>10s}")
        for name, median, p99 in rows:
            print(f'{name:42s}{median:10.0f}{p99:10.0f}')
        print(f"{'total':42s}{sum(r[1] for r in rows):10.0f}")
    return 0


if __name__ == '__main__':
    sys.exit(main())
