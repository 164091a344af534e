"""
LSTM inference cost per cycle: the shipped model for N vehicles, re-run windows against streams.

Times ``Predictor.predict_with_ttlc`` on N windows (the batch form that evaluation runs), 80 %
of them with a full history and the rest shorter (as in traffic where vehicles come and go),
once with the ``.pt`` run by torch and once with its ``.npz`` export run by numpy, both on one
thread; and the streaming form the nodes run (``model.streaming.WindowStreams``: push one row
per vehicle, read the hidden states, both heads: what a prediction waits for; then ``finish``,
the younger windows' steps that a node runs after publishing), in steady state. The three are
called alternately, ``--repeat`` times each, so that they see the same load; min and median
each, and the largest difference of the batch outputs. ``--profile`` prints where the time goes
(cProfile, top entries). The machine is shared: the minimum is the figure to compare between
runs.

    source tools/env.sh && python tools/bench_inference.py [--vehicles 100 400] [--repeat 20]
"""

from __future__ import annotations

import argparse
import cProfile
from pathlib import Path
import pstats
import sys
import time

from lc_predictor.model.checkpoint import load_checkpoint
from lc_predictor.model.inference import Predictor
from lc_predictor.model.streaming import WindowStreams
from lc_predictor.stages.defaults import DEFAULT_MODEL
import numpy as np

SHIPPED = DEFAULT_MODEL


def windows_for(n: int, predictor: Predictor, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Return n raw windows around the training distribution and history lengths (80 % full)."""
    rng = np.random.default_rng(seed)
    norm = predictor.loaded.normalisation
    windows = norm.mean + norm.std * rng.normal(
        size=(n, predictor.steps, len(predictor.feature_names)))
    lengths = np.where(rng.random(n) < 0.8, predictor.steps, rng.integers(10, predictor.steps, n))
    return windows.astype(np.float32), lengths


def main(argv: list[str] | None = None) -> int:
    """Print the timings (and the profile)."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('--vehicles', type=int, nargs='+', default=[100, 400])
    parser.add_argument('--repeat', type=int, default=20)
    parser.add_argument('--model', type=Path, default=SHIPPED, help='.pt with its .npz beside')
    parser.add_argument('--profile', action='store_true', help='print the cProfile top entries')
    args = parser.parse_args(argv)
    backends = {'torch': Predictor(load_checkpoint(args.model)),
                'numpy': Predictor.from_checkpoint(args.model)}
    if backends['numpy'].backend != 'numpy':
        print(f'no .npz beside {args.model}: python -m lc_predictor.model.checkpoint '
              f'{args.model}', file=sys.stderr)
        return 1
    for predictor in backends.values():
        predictor.set_threads(1)
    numpy_side = backends['numpy']
    print(f'model: windows of {numpy_side.steps} steps restarting every '
          f'{numpy_side.restart_steps} (longest {numpy_side.window_capacity})')
    print(f'{"vehicles":>8} {"torch min":>10} {"median":>8} {"numpy min":>10} {"median":>8} '
          f'{"numpy/torch":>11} {"max |diff|":>11} {"stream min":>11} {"median":>8} '
          f'{"finish min":>10} {"median":>8}  (ms: predict_with_ttlc; stream: one frame of the '
          f'node before its output, finish: after it)')
    for n in args.vehicles:
        windows, lengths = windows_for(n, backends['torch'])
        outputs = {name: p.predict_with_ttlc(windows, lengths) for name, p in backends.items()}
        diff = max(float(np.abs(a - b).max()) for a, b in zip(*outputs.values()))
        times: dict[str, list[float]] = {name: [] for name in (*backends, 'stream', 'finish')}
        streams, ids = WindowStreams(numpy_side), np.arange(n)
        rows = numpy_side.normalise(windows[:, -1])
        frame = 0
        for frame in range(numpy_side.window_capacity + 1):  # steady state: every window open
            streams.push(frame, ids, rows)
        for _ in range(args.repeat):
            for name, predictor in backends.items():
                start = time.perf_counter()
                predictor.predict_with_ttlc(windows, lengths)
                times[name].append((time.perf_counter() - start) * 1e3)
            frame += 1
            start = time.perf_counter()
            streams.push(frame, ids, rows)
            streams.predict(ids)
            after = time.perf_counter()
            streams.finish()
            times['stream'].append((after - start) * 1e3)
            times['finish'].append((time.perf_counter() - after) * 1e3)
        best = {name: min(t) for name, t in times.items()}
        print(f'{n:8d} {best["torch"]:10.1f} {np.median(times["torch"]):8.1f} '
              f'{best["numpy"]:10.1f} {np.median(times["numpy"]):8.1f} '
              f'{best["numpy"] / best["torch"]:11.2f} {diff:11.1e} {best["stream"]:11.2f} '
              f'{np.median(times["stream"]):8.2f} {best["finish"]:10.2f} '
              f'{np.median(times["finish"]):8.2f}')
        if args.profile:
            for name, predictor in backends.items():
                profile = cProfile.Profile()
                profile.enable()
                for _ in range(5):
                    predictor.predict_with_ttlc(windows, lengths)
                profile.disable()
                print(f'-- {name}, {n} vehicles, 5 calls')
                pstats.Stats(profile).sort_stats('tottime').print_stats(6)
    return 0


if __name__ == '__main__':
    sys.exit(main())
