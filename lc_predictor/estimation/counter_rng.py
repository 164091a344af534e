"""
Counter-based random numbers: each value is a hash of where it is drawn, not a stream position.

A stateful generator shared by many vehicles hands each vehicle the numbers left over by the
others, so one extra object, or one fitting step more for another vehicle, changes every later
draw of everyone. Here each of N problems (rows) has a 64-bit key, hashed from its coordinates
(for the estimator: seed, vehicle id, frame), and value ``j`` of the ``d``-th draw of a row is
``mix64(mix64(key ^ mix64(d + G)) + (j + 1) G)``: a function of the row's key, the draw count
and the element only, whatever the other rows are. ``mix64`` is the splitmix64 finaliser
(Steele, Lea & Flood 2014, constants of Vigna's ``splitmix64.c``), a bijection of 64-bit words
with full avalanche; ``G`` is the golden-ratio increment of splitmix64. Like Random123's
counter-based generators (Salmon et al. 2011) this needs no state beyond the draw count.

:class:`CounterRandom` has the calls of ``numpy.random.Generator`` the GA uses (``random``,
``uniform``, ``integers``, ``normal``), with ``size[0]`` the number of rows, so the GA
(:mod:`lc_predictor.estimation.ga`) takes either. Uniforms have 53 bits; integers scale a
uniform (bias below 2^-40 for the GA's ranges); normals are Box-Muller from one 64-bit word
(32 bits each for radius and angle, so |z| <= 6.7). All operations are array operations over
all rows at once.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MUL1 = np.uint64(0xBF58476D1CE4E5B9)
_MUL2 = np.uint64(0x94D049BB133111EB)
_TWO_PI = 2.0 * np.pi


def mix64(x: np.ndarray) -> np.ndarray:
    """
    Return the splitmix64 finaliser of a uint64 array (a bijection; the input is not changed).

    :param x: uint64 array of any shape.
    """
    x = np.array(x, dtype=np.uint64)
    x ^= x >> np.uint64(30)
    x *= _MUL1
    x ^= x >> np.uint64(27)
    x *= _MUL2
    x ^= x >> np.uint64(31)
    return x


def _as_words(values: np.ndarray | int) -> np.ndarray:
    """Return integers as uint64 words (negative ones wrap, so every int64 has its own word)."""
    return np.asarray(values, dtype=np.int64).astype(np.uint64)


def problem_keys(seed: int, *coordinates: np.ndarray | int) -> np.ndarray:
    """
    Return one 64-bit key per row from a seed and integer coordinates (broadcast together).

    :param seed: the run's seed.
    :param coordinates: integer scalars or (N,) arrays, e.g. vehicle ids and frame indices.
    :return: (N,) uint64 keys (N = 1 if every coordinate is a scalar).
    """
    key = mix64(_as_words(seed).reshape(1) + _GOLDEN)
    for value in coordinates:
        key = mix64(key ^ mix64(_as_words(value).reshape(-1) + _GOLDEN))
    return key


class CounterRandom:
    """Random numbers for N rows, each row a function of its key and the draw count only."""

    def __init__(self, keys: np.ndarray, draws: int = 0) -> None:
        """
        Start the draws of N rows.

        :param keys: (N,) uint64 keys, e.g. from :func:`problem_keys`.
        :param draws: draws already made (a subset continues its parent's count).
        """
        self.keys = np.asarray(keys, dtype=np.uint64).reshape(-1)
        self.draws = int(draws)

    def __len__(self) -> int:
        """Return the number of rows."""
        return int(self.keys.shape[0])

    def subset(self, rows: np.ndarray) -> 'CounterRandom':
        """Return the selected rows (bool mask or indices); their numbers stay the same."""
        return CounterRandom(self.keys[rows], self.draws)

    def bits(self, size: Sequence[int]) -> np.ndarray:
        """
        Return the next draw as uint64 words of shape ``size`` (``size[0]`` = rows).

        :raises ValueError: if ``size[0]`` is not the number of rows.
        """
        size = tuple(int(s) for s in np.atleast_1d(size))
        if not size or size[0] != len(self):
            raise ValueError(f'size {size} must start with the row count {len(self)}')
        draw = mix64(np.asarray([self.draws], dtype=np.uint64) + _GOLDEN)
        self.draws += 1
        row_keys = mix64(self.keys ^ draw)
        per_row = int(np.prod(size[1:], dtype=np.int64))
        offsets = (np.arange(1, per_row + 1, dtype=np.uint64) * _GOLDEN)
        return mix64(row_keys[:, None] + offsets[None, :]).reshape(size)

    def random(self, size: Sequence[int]) -> np.ndarray:
        """Return uniform float64 values in [0, 1) of shape ``size``."""
        return (self.bits(size) >> np.uint64(11)) * (1.0 / 2.0 ** 53)

    def uniform(self, low: float = 0.0, high: float = 1.0,
                size: Sequence[int] = (1,)) -> np.ndarray:
        """Return uniform values in [low, high) of shape ``size``."""
        return low + (high - low) * self.random(size)

    def integers(self, low: int, high: int, size: Sequence[int] = (1,)) -> np.ndarray:
        """Return int64 values uniform in [low, high) of shape ``size``."""
        span = int(high) - int(low)
        if span < 1:
            raise ValueError(f'high must be > low, got [{low}, {high})')
        drawn = np.floor(self.random(size) * span).astype(np.int64)
        return int(low) + np.minimum(drawn, span - 1)

    def normal(self, loc: float = 0.0, scale: float = 1.0,
               size: Sequence[int] = (1,)) -> np.ndarray:
        """Return normal values (Box-Muller from one word per value) of shape ``size``."""
        word = self.bits(size)
        # radius from the high 32 bits in (0, 1], angle from the low 32 bits in [0, 1)
        radius = ((word >> np.uint64(32)) + np.uint64(1)) * (1.0 / 2.0 ** 32)
        angle = (word & np.uint64(0xFFFFFFFF)) * (_TWO_PI / 2.0 ** 32)
        return loc + scale * (np.sqrt(-2.0 * np.log(radius)) * np.cos(angle))
