"""
LSTM inference cost per cycle: the shipped model on N windows of 30 steps, one torch thread.

Times ``Predictor.predict`` (what the predictor runs every cycle) for N vehicles, 80 % of them
with a full 30-step history and the rest shorter (as in traffic where vehicles come and go),
min and median of ``--repeat`` calls, and prints where the time goes (cProfile, top entries).
The machine is shared: the minimum is the figure to compare between runs.

    source tools/env.sh && python tools/bench_inference.py [--vehicles 100 400] [--repeat 20]
"""

from __future__ import annotations

import argparse
import cProfile
from pathlib import Path
import pstats
import sys
import time

import lc_predictor
from lc_predictor.model.inference import Predictor
import numpy as np
import torch


def windows_for(n: int, predictor: Predictor, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Return n raw windows and history lengths (80 % full)."""
    rng = np.random.default_rng(seed)
    windows = rng.normal(size=(n, predictor.steps, len(predictor.feature_names)))
    lengths = np.where(rng.random(n) < 0.8, predictor.steps, rng.integers(10, predictor.steps, n))
    return windows.astype(np.float32), lengths


def main(argv: list[str] | None = None) -> int:
    """Print the timings and the profile."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('--vehicles', type=int, nargs='+', default=[100, 400])
    parser.add_argument('--repeat', type=int, default=20)
    parser.add_argument('--profile', action='store_true', help='print the cProfile top entries')
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    predictor = Predictor.from_checkpoint(
        Path(lc_predictor.__file__).parent / 'models' / 'lane_change_lstm.pt')
    for n in args.vehicles:
        windows, lengths = windows_for(n, predictor)
        predictor.predict(windows, lengths)
        times = []
        for _ in range(args.repeat):
            start = time.perf_counter()
            predictor.predict(windows, lengths)
            times.append((time.perf_counter() - start) * 1e3)
        print(f'{n} vehicles: predict min {min(times):.1f} ms, median {np.median(times):.1f} ms, '
              f'{min(times) / n * 1e3:.0f} us per vehicle (min)')
        if args.profile:
            profile = cProfile.Profile()
            profile.enable()
            for _ in range(5):
                predictor.predict(windows, lengths)
            profile.disable()
            pstats.Stats(profile).sort_stats('tottime').print_stats(6)
    return 0


if __name__ == '__main__':
    sys.exit(main())
