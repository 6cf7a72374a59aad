"""The seeded order generator: determinism, daily volume, human-only share, order fields."""

from __future__ import annotations

import statistics

import numpy as np
import pytest

from app.domain.params import BASELINE, PRESETS
from sim_client.arrivals import OrderGenerator, arrival_profile


@pytest.fixture(scope="module")
def baseline_gen() -> OrderGenerator:
    return OrderGenerator(BASELINE, 1)


def test_same_triple_same_orders(baseline_gen: OrderGenerator) -> None:
    """The same (scenario, seed, day) always yields identical orders, even from a fresh generator."""
    again = OrderGenerator(BASELINE, 1)
    assert baseline_gen.day(3) == again.day(3)
    assert baseline_gen.day(3) == baseline_gen.day(3)
    assert np.array_equal(baseline_gen.profile, again.profile)


def test_different_day_or_seed_differs(baseline_gen: OrderGenerator) -> None:
    """Another day or another seed yields different orders."""
    assert baseline_gen.day(0) != baseline_gen.day(1)
    assert baseline_gen.day(0) != OrderGenerator(BASELINE, 2).day(0)


def test_baseline_days_average_the_papers_volume(baseline_gen: OrderGenerator) -> None:
    """20 baseline days average between 2,560 and 2,680 orders (paper: 2,618)."""
    counts = [sum(len(e) for e in baseline_gen.day(d)) for d in range(20)]
    assert 2560 <= statistics.fmean(counts) <= 2680
    assert statistics.pstdev(counts) < 60  # day-to-day spread is small (~17 in the reference)


def test_orders_are_well_formed(baseline_gen: OrderGenerator) -> None:
    """Each day has one list per epoch; orders sit on shelf nodes, arrive at their epoch, are due 15 min later."""
    day = baseline_gen.day(2)
    shelves = set(baseline_gen.layout.shelf_nodes)
    assert len(day) == BASELINE.epochs
    ids = [o.id for e in day for o in e]
    assert len(ids) == len(set(ids))
    assert ids == [str(k) for k in range(len(ids))]
    for e, orders in enumerate(day):
        for o in orders:
            assert o.node in shelves
            assert o.arrival == e * 5.0
            assert o.deadline == o.arrival + 15.0
            assert o.human_only is False  # the baseline has no human-only orders


def test_human_only_share_is_roughly_p() -> None:
    """With a 40 % human-only share, about 40 % of the orders are human-only."""
    gen = OrderGenerator(PRESETS["human-only-40"], 3)
    flags = [o.human_only for d in range(3) for e in gen.day(d) for o in e]
    assert len(flags) > 7000
    assert abs(statistics.fmean(flags) - 0.4) < 0.03
    gen20 = OrderGenerator(PRESETS["human-only-20"], 3)
    flags20 = [o.human_only for e in gen20.day(0) for o in e]
    assert abs(statistics.fmean(flags20) - 0.2) < 0.04


def test_profile_and_location_weights(baseline_gen: OrderGenerator) -> None:
    """The profile rises to a peak about two thirds into the day; location weights are per-epoch distributions."""
    prof = baseline_gen.profile
    assert prof.shape == (288,)
    assert (prof >= 0).all()
    smooth = np.convolve(prof, np.ones(15) / 15, mode="same")
    assert 0.5 * 288 <= int(np.argmax(smooth)) <= 0.8 * 288
    assert prof[:30].mean() < prof[170:210].mean()
    w = baseline_gen.location_weights
    assert w.shape == (288, 80)
    assert np.allclose(w.sum(axis=1), 1.0)
    assert (w >= 0).all()


def test_exact_profile_is_smooth_and_smaller() -> None:
    """The exact Beta(5,2) profile peaks near 2/3 of the day, is not inflated, and yields ~2,490 orders a day."""
    exact = arrival_profile(288, 5.0, "exact", np.random.default_rng(0))
    assert abs(int(np.argmax(exact)) - 0.655 * 288) <= 3
    assert exact.max() == pytest.approx(5.0 * 30 * 0.8**4 * 0.2, rel=1e-3)
    # mean of pdf(ppf(u)) over u is the integral of pdf^2 = 900 * B(9, 3) = 1.818..., times 5 per epoch
    assert exact.sum() == pytest.approx(288 * 5 * 900 * 2 / 990, rel=0.02)
    for seed in range(3):
        sampled = arrival_profile(288, 5.0, "sampled", np.random.default_rng(seed))
        assert sampled.sum() > exact.sum()  # the histogram method's inflation
    gen = OrderGenerator(BASELINE.replace(arrival_profile="exact"), 0)
    mean = statistics.fmean(sum(len(e) for e in gen.day(d)) for d in range(3))
    assert 2440 <= mean <= 2540  # int() truncation takes ~0.5 an epoch off the profile's total


def test_every_seed_averages_within_the_papers_range() -> None:
    """For any seed, baseline days average within 2,560-2,680 orders (the issue's acceptance range)."""
    for seed in range(10):
        gen = OrderGenerator(BASELINE, seed)
        mean = statistics.fmean(sum(len(e) for e in gen.day(d)) for d in range(3))
        assert 2560 <= mean <= 2680, (seed, mean)


def test_short_horizon_scales_epochs() -> None:
    """A shorter horizon gives one order list per epoch of that horizon."""
    sc = BASELINE.replace(horizon_minutes=60.0)
    day = OrderGenerator(sc, 1).day(0)
    assert len(day) == 12
    assert all(o.arrival == e * 5.0 for e, orders in enumerate(day) for o in orders)
