"""Percentiles of timing samples, by one method: the nearest rank, ``sorted(xs)[round(q * (n - 1))]``."""

from __future__ import annotations

from collections.abc import Iterable
from typing import TypeVar, overload

E = TypeVar("E")


@overload
def percentile(xs: Iterable[float], q: float) -> float: ...
@overload
def percentile(xs: Iterable[float], q: float, empty: E) -> float | E: ...
def percentile(xs: Iterable[float], q: float, empty: object = float("nan")) -> object:
    """The ``q`` quantile (0 <= q <= 1) of ``xs``: the sample at rank ``round(q * (n - 1))`` of the sorted
    samples (no interpolation, so it is always one of the samples); ``empty`` when there are none."""
    s = sorted(xs)
    if not s:
        return empty
    return s[min(len(s) - 1, int(round(q * (len(s) - 1))))]
