"""
Evolving Takagi-Sugeno (eTS) online clustering of IDM estimates, batched over vehicles.

Angelov & Filev, "An approach to online identification of Takagi-Sugeno fuzzy models",
IEEE Trans. SMC-B 34(1), 2004, eqs. (18)-(21), applied as in the lane-change paper to the
per-vehicle stream ``z_t`` of estimates ``theta* = [T, a, delta]``:

1. Potential of the new point (Cauchy-type, computed recursively)::

       P_t(z_t) = (t - 1) / ((t - 1)(a_t + 1) - 2 c_t + b_t)
       a_t = sum_j (z_t^j)^2,   b_t = sum_{l<t} sum_j (z_l^j)^2,
       c_t = sum_j z_t^j f_t^j,  f_t^j = sum_{l<t} z_l^j

   which equals ``1 / (1 + sum_{l<=t} ||z_t - z_l||^2 / (t - 1))``.
2. Recursive update of every centre's potential (same definition, one more point)::

       P_t(z*) = (t - 1) P_{t-1}(z*) / (t - 2 + P_{t-1}(z*) + P_{t-1}(z*) ||z* - z_t||^2)

   The paper writes the distance as ``d_t(t-1)``; the form above, with the distance between
   the centre and the *new* point, is the one that keeps the recursion equal to the batch
   definition (checked in ``test/test_ets_clustering.py``).
3. If ``P_t(z_t)`` exceeds every centre's potential: replace the nearest centre by ``z_t`` if it
   is closer than ``epsilon``, else add ``z_t`` as a new centre. The new centre is chosen.
4. Otherwise choose the most similar centre, ``argmax_i exp(-||z_t - z*_i||^2 / var_i)``.

Choices where the paper is silent or ambiguous:

- Scaling: distances and potentials are computed on ``z = (theta - lower) / (upper - lower)``
  with the hard estimation bounds, so the three parameters are in [0, 1] and ``epsilon = 0.45``
  is a distance in that unit cube.
- ``var_i`` is the mean squared distance of the points assigned to centre ``i`` to it; a centre
  with fewer than two members (or zero spread) uses ``epsilon^2``.
- ``q``: the paper names ``q = 7`` in the centre update without defining it further. Here it is
  the number of centres each vehicle may hold (the capacity of the batched centre array); when
  a new centre is due and all ``q`` are taken, it replaces the centre with the lowest potential.
  This keeps per-vehicle memory bounded and the state a fixed-shape array.
- ``memory`` (the estimator's ``ets_memory``, default 7 there, the other reading of ``q``):
  with ``m > 0`` every potential of step 1 and 2 is the same Cauchy potential taken over the
  last ``m`` estimates only (the new one included), computed directly rather than recursively.
  Over all points, the centres of a long first regime keep the highest potential for as long
  as that regime lasted, so a new regime gets no centre of its own; with a window the new
  regime's points win once they fill it. ``memory = 0`` is the recursion above, unchanged.
"""

from __future__ import annotations

from lc_predictor.estimation.idm import LOWER_BOUNDS, UPPER_BOUNDS
import numpy as np

_SCALE = UPPER_BOUNDS - LOWER_BOUNDS
_STATE = ('t', 'b', 'f', 'centres', 'potential', 'members', 'sq_sum', 'n_centres', 'recent')


def scale_parameters(theta: np.ndarray) -> np.ndarray:
    """Map [T, a, delta] rows into the unit cube of the hard bounds."""
    return (np.asarray(theta, dtype=np.float64) - LOWER_BOUNDS) / _SCALE


def unscale_parameters(z: np.ndarray) -> np.ndarray:
    """Map unit-cube rows back to [T, a, delta]."""
    return LOWER_BOUNDS + np.asarray(z, dtype=np.float64) * _SCALE


class EtsClusters:
    """eTS clustering state of many vehicles, stored in slots of fixed-shape arrays."""

    def __init__(self, capacity: int, max_centres: int = 7, epsilon: float = 0.45,
                 memory: int = 0) -> None:
        """
        Allocate state for ``capacity`` vehicle slots.

        :param capacity: initial number of slots (grows with :meth:`resize`).
        :param max_centres: centres per vehicle (the paper's ``q``).
        :param epsilon: replace-instead-of-add distance in the scaled space.
        :param memory: 0: potentials over all past estimates (the recursion); m > 0: over the
            last m estimates only (a sliding window, computed directly).
        """
        if max_centres < 1:
            raise ValueError(f'max_centres must be >= 1, got {max_centres}')
        if not epsilon > 0.0:
            raise ValueError(f'epsilon must be > 0, got {epsilon}')
        if memory < 0:
            raise ValueError(f'memory must be >= 0, got {memory}')
        self.max_centres = int(max_centres)
        self.epsilon = float(epsilon)
        self.memory = int(memory)
        self._allocate(capacity)

    def _allocate(self, capacity: int) -> None:
        q = self.max_centres
        self.t = np.zeros(capacity, dtype=np.int64)
        self.b = np.zeros(capacity)
        self.f = np.zeros((capacity, 3))
        self.centres = np.zeros((capacity, q, 3))
        self.potential = np.zeros((capacity, q))
        self.members = np.zeros((capacity, q), dtype=np.int64)
        self.sq_sum = np.zeros((capacity, q))
        self.n_centres = np.zeros(capacity, dtype=np.int64)
        self.recent = np.zeros((capacity, max(self.memory, 1), 3))

    @property
    def capacity(self) -> int:
        """Return the number of slots."""
        return int(self.t.shape[0])

    def resize(self, capacity: int) -> None:
        """Grow to ``capacity`` slots, keeping the state of existing slots."""
        old = {name: getattr(self, name) for name in
               _STATE}
        keep = min(capacity, self.capacity)
        self._allocate(capacity)
        for name, value in old.items():
            getattr(self, name)[:keep] = value[:keep]

    def reset(self, slots: np.ndarray) -> None:
        """Forget the clustering of the given slots."""
        for name in _STATE:
            getattr(self, name)[slots] = 0

    def centre(self, slots: np.ndarray, index: np.ndarray) -> np.ndarray:
        """Return the unscaled [T, a, delta] of centre ``index`` of each slot (index >= 0)."""
        return unscale_parameters(self.centres[slots, np.maximum(index, 0)])

    def update(self, slots: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """
        Feed one new estimate per slot and return the chosen centre index per slot.

        :param slots: (N,) distinct slot indices.
        :param theta: (N, 3) new [T, a, delta] estimates (finite, inside the hard bounds).
        :return: (N,) index of the chosen centre ``c*`` in each slot.
        """
        slots = np.asarray(slots, dtype=np.int64)
        n = slots.shape[0]
        z = scale_parameters(theta)
        rows = np.arange(n)
        t = self.t[slots] + 1
        q = self.max_centres
        count = self.n_centres[slots]
        exists = np.arange(q)[None, :] < count[:, None]
        centres = self.centres[slots]
        potential = self.potential[slots]
        sq_dist = ((centres - z[:, None, :]) ** 2).sum(axis=2)

        a_t = (z * z).sum(axis=1)
        c_t = (z * self.f[slots]).sum(axis=1)
        tm1 = (t - 1).astype(np.float64)
        denominator = tm1 * (a_t + 1.0) - 2.0 * c_t + self.b[slots]
        p_new = np.where(t > 1, tm1 / np.where(t > 1, denominator, 1.0), 1.0)
        if self.memory:
            p_new, updated = self._window_potentials(slots, z, centres, t)
        else:
            updated = tm1[:, None] * potential / np.maximum(
                (t - 2)[:, None] + potential + potential * sq_dist, 1e-12)
        potential = np.where(exists & (t > 1)[:, None], updated, 0.0)

        masked_sq = np.where(exists, sq_dist, np.inf)
        nearest = masked_sq.argmin(axis=1)
        near_enough = masked_sq[rows, nearest] < self.epsilon ** 2
        top = np.where(exists, potential, -np.inf).max(axis=1)
        renew = (count == 0) | (p_new > top)
        replace = renew & near_enough & (count > 0)
        add = renew & ~replace
        lowest = np.where(exists, potential, np.inf).argmin(axis=1)
        new_index = np.where(count < q, count, lowest)
        target = np.where(replace, nearest, new_index)

        var = np.where(self.members[slots] >= 2,
                       self.sq_sum[slots] / np.maximum(self.members[slots], 1), 0.0)
        var = np.where(var > 0.0, var, self.epsilon ** 2)
        similarity = np.where(exists, -sq_dist / var, -np.inf)
        chosen = np.where(renew, target, similarity.argmax(axis=1))

        members = self.members[slots]
        sq_sum = self.sq_sum[slots]
        centres[renew, target[renew]] = z[renew]
        potential[renew, target[renew]] = p_new[renew]
        members[add, target[add]] = 0
        sq_sum[add, target[add]] = 0.0
        members[rows, chosen] += 1
        sq_sum[rows, chosen] += np.where(renew, 0.0, sq_dist[rows, chosen])

        self.t[slots] = t
        self.b[slots] += a_t
        self.f[slots] += z
        self.centres[slots] = centres
        self.potential[slots] = potential
        self.members[slots] = members
        self.sq_sum[slots] = sq_sum
        self.n_centres[slots] = np.where(add & (count < q), count + 1, count)
        if self.memory:
            self.recent[slots, (t - 1) % self.memory] = z
        return chosen

    def _window_potentials(self, slots: np.ndarray, z: np.ndarray, centres: np.ndarray,
                           t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return the potentials of the new points and of the centres over the last m points."""
        m = self.memory
        held = np.minimum(t - 1, m)  # earlier points in the window before this one
        # the window of this cycle: the newest m points, the new one included
        keep = np.arange(m)[None, :] < held[:, None]
        oldest = (t - 1) % m  # ring position overwritten by the new point when full
        keep &= ~((held == m)[:, None] & (np.arange(m)[None, :] == oldest[:, None]))
        recent = self.recent[slots]
        n_points = keep.sum(axis=1) + 1
        norm = np.maximum(n_points - 1, 1).astype(np.float64)
        d_new = np.where(keep, ((recent - z[:, None, :]) ** 2).sum(axis=2), 0.0)
        p_new = 1.0 / (1.0 + d_new.sum(axis=1) / norm)
        d_c = ((centres[:, :, None, :] - recent[:, None, :, :]) ** 2).sum(axis=3)
        d_c = np.where(keep[:, None, :], d_c, 0.0).sum(axis=2)
        d_c += ((centres - z[:, None, :]) ** 2).sum(axis=2)
        return np.where(t > 1, p_new, 1.0), 1.0 / (1.0 + d_c / norm[:, None])
