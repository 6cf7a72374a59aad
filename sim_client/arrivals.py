"""The order arrival model of the paper / the authors' generator, seeded.

* Mean orders per epoch: a Beta(5, 2) profile times ``arrival_multiplier``. ``sampled``
  (the default, the authors' method): 10,000 Beta(5,2) draws, a 1,000-bin density
  histogram, that histogram's cumulative distribution read at the epochs' equally
  spaced levels (0 and 1 excluded) to get one quantile point per epoch, and the density
  of the bin starting at each point. ``exact``: the Beta(5,2) density at the exact quantiles.
  The sampled profile is noisy: its total over the day ranges about 2,700-2,900 mean orders
  across sample seeds (mean 2,790). It is drawn from the scenario's ``profile_seed``; the
  default (172) is a sample whose total, 2,758.8, matches the authors' recorded profile
  (2,758.4; about 2,617 orders a day after truncation), so generated days have the paper's volume.
* Count at an epoch: ``int(Normal(mean, 1))`` (truncation toward zero), drawn again while
  negative.
* Pick-up node: per epoch of the day, one Poisson(1) draw per shelf node, normalised
  (drawn again in the rare case all are zero); each order's node follows that epoch's
  weights. Location weights are drawn once per generator (scenario, seed) and shared
  by all its days; the profile once per ``profile_seed``.
* Human-only flag: Bernoulli(``human_only_share``).

A (scenario, seed, day) triple always yields the same orders: day ``d`` draws from
``numpy.random.default_rng([seed, d])``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from app.domain.layout import Layout, load_layout
from app.domain.model import Order
from app.domain.params import Scenario

PROFILE_SAMPLES = 10_000
PROFILE_BINS = 1_000


def _beta52_pdf(x: np.ndarray) -> np.ndarray:
    return 30.0 * x**4 * (1.0 - x)  # B(5,2) = 1/30


def _beta52_ppf(q: np.ndarray) -> np.ndarray:
    # CDF(x) = 6x^5 - 5x^6 is monotone on [0, 1]; invert by bisection (vectorised)
    lo = np.zeros_like(q)
    hi = np.ones_like(q)
    for _ in range(60):
        mid = (lo + hi) / 2
        below = 6 * mid**5 - 5 * mid**6 < q
        lo = np.where(below, mid, lo)
        hi = np.where(below, hi, mid)
    return (lo + hi) / 2


def arrival_profile(epochs: int, multiplier: float, method: str, rng: np.random.Generator) -> np.ndarray:
    """Mean orders per epoch (length ``epochs``)."""
    levels = np.linspace(0.0, 1.0, epochs + 2)[1:-1]
    if method == "exact":
        return multiplier * _beta52_pdf(_beta52_ppf(levels))
    draws = rng.beta(5.0, 2.0, size=PROFILE_SAMPLES)
    density, edges = np.histogram(draws, bins=PROFILE_BINS, density=True)
    cdf = np.cumsum(density * np.diff(edges))
    idx = np.searchsorted(cdf, levels, side="left")
    idx = np.clip(idx, 0, PROFILE_BINS - 1)
    return multiplier * density[idx]


@dataclass(frozen=True)
class OrderGenerator:
    """Orders for any day of one (scenario, seed)."""

    scenario: Scenario
    seed: int

    @cached_property
    def layout(self) -> Layout:
        return load_layout(self.scenario.layout)

    @cached_property
    def _tables(self) -> tuple[np.ndarray, np.ndarray]:
        sc = self.scenario
        profile_rng = np.random.default_rng([sc.profile_seed, 2**31 - 1])
        profile = arrival_profile(sc.epochs, sc.arrival_multiplier, sc.arrival_profile, profile_rng)
        rng = np.random.default_rng([self.seed, 2**31 - 3])  # generator-wide stream, disjoint from days
        shelves = len(self.layout.shelf_nodes)
        weights = np.empty((sc.epochs, shelves))
        for e in range(sc.epochs):
            w = rng.poisson(1.0, size=shelves).astype(float)
            while w.sum() == 0:
                w = rng.poisson(1.0, size=shelves).astype(float)
            weights[e] = w / w.sum()
        return profile, weights

    @property
    def profile(self) -> np.ndarray:
        return self._tables[0]

    @property
    def location_weights(self) -> np.ndarray:
        return self._tables[1]

    def day(self, day: int) -> list[list[Order]]:
        """The orders of ``day``, one list per epoch, ids ``"<k>"`` in arrival order."""
        sc = self.scenario
        profile, weights = self._tables
        rng = np.random.default_rng([self.seed, day])
        shelves = np.array(self.layout.shelf_nodes)
        out: list[list[Order]] = []
        k = 0
        for e in range(sc.epochs):
            count = int(rng.normal(profile[e], 1.0))
            while count < 0:
                count = int(rng.normal(profile[e], 1.0))
            minute = e * sc.epoch_minutes
            nodes = rng.choice(shelves, size=count, p=weights[e]) if count else np.zeros(0, dtype=int)
            human = rng.random(count) < sc.human_only_share if count else np.zeros(0, dtype=bool)
            epoch_orders = []
            for j in range(count):
                epoch_orders.append(
                    Order(
                        id=str(k),
                        node=int(nodes[j]),
                        arrival=minute,
                        deadline=minute + sc.max_delay,
                        human_only=bool(human[j]),
                    )
                )
                k += 1
            out.append(epoch_orders)
        return out
