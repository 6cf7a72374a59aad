"""Proportional prioritized experience replay (Schaul et al.), as in the paper's Algorithm 3.

An experience is what one decision epoch teaches: each worker's previous post-decision
features and the candidates of the epoch that followed (None after the last epoch of a
day: the terminal experience, target 0). Sampling probability ``P(i) = p_i^alpha / sum p^alpha``;
importance weights ``w_i = (N * P(i))^-beta / max_j w_j`` over the sampled batch; new
experiences enter with the largest priority so far; priorities are the experiences'
absolute TD errors plus ``eps``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from app.policies.neuradp.features import Candidates


class Experience(NamedTuple):
    """Each worker's previous post-decision features and the next epoch's candidates (None: terminal).

    ``taken``: per worker, the immediate score of the action the learning policy took at that
    epoch (what n-step targets add up; None for a terminal experience and in buffers written
    before there were n-step targets).
    """

    prev_nodes: np.ndarray
    prev_floats: np.ndarray
    cands: Candidates | None
    taken: np.ndarray | None = None


def importance_weights(prio: np.ndarray, idx: np.ndarray, alpha: float, beta: float) -> np.ndarray:
    """``(N * P(i))^-beta`` for the sampled ``idx``, normalised by their maximum (N = len(prio))."""
    p = prio.astype(np.float64) ** alpha
    p = p / p.sum()
    w = (len(prio) * p[idx]) ** (-beta)
    return (w / w.max()).astype(np.float32)


class ReplayBuffer:
    """A ring buffer of experiences with proportional priorities (sampling is O(size): fine at ~10^4)."""

    def __init__(self, capacity: int, alpha: float, eps: float = 1e-3) -> None:
        self.capacity = capacity
        self.alpha = alpha
        self.eps = eps
        self.items: list[Experience] = []
        self.prio = np.zeros(capacity, dtype=np.float64)
        #: per slot: a counter bumped whenever the slot is overwritten (target caches key on it)
        self.version = np.zeros(capacity, dtype=np.int64)
        self.pos = 0

    def __len__(self) -> int:
        return len(self.items)

    def add(self, exp: Experience) -> int:
        """Store ``exp`` with the largest priority so far (1 in an empty buffer); returns its slot."""
        p = self.prio[: len(self.items)].max() if self.items else 1.0
        slot = self.pos
        if len(self.items) < self.capacity:
            self.items.append(exp)
        else:
            self.items[slot] = exp
        self.prio[slot] = p
        self.version[slot] += 1
        self.pos = (self.pos + 1) % self.capacity
        return slot

    def successor(self, slot: int) -> int | None:
        """The slot of the experience added right after the one in ``slot`` (None: it is the newest)."""
        if not self.items or slot == (self.pos - 1) % self.capacity:
            return None
        nxt = (slot + 1) % self.capacity
        return nxt if nxt < len(self.items) else None

    def probabilities(self) -> np.ndarray:
        p = self.prio[: len(self.items)] ** self.alpha
        return p / p.sum()

    def sample(self, n: int, beta: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """``n`` slots drawn with probability ``P(i)`` (with replacement) and their importance weights."""
        idx = rng.choice(len(self.items), size=n, p=self.probabilities())
        return idx, importance_weights(self.prio[: len(self.items)], idx, self.alpha, beta)

    def update(self, idx: np.ndarray, td_abs: np.ndarray) -> None:
        """New priorities ``|TD error| + eps`` for the slots ``idx``."""
        self.prio[idx] = np.asarray(td_abs, dtype=np.float64) + self.eps
