"""Policies by name."""

from __future__ import annotations

from typing import Any

from app.policies.base import GreedyNearestPolicy, HoldPolicy, PolicyBase
from app.policies.myopic import MyopicHeuristic, MyopicILP

BENCHMARK_POLICIES = ("myopic-ilp", "hf-20", "hf-40", "hf-60", "rf-20", "rf-40", "rf-60")
TEST_POLICIES = ("greedy", "hold")


class UnknownPolicy(ValueError):
    pass


def policy_names() -> tuple[str, ...]:
    return ("neuradp", *BENCHMARK_POLICIES, *TEST_POLICIES)


def make_policy(name: str, **kwargs: Any) -> PolicyBase:
    """Build a policy by name: neuradp, myopic-ilp, hf-20/40/60, rf-20/40/60, greedy, hold."""
    key = name.lower()
    if key == "myopic-ilp":
        return MyopicILP(**kwargs)
    if key[:3] in ("hf-", "rf-") and key[3:] in ("20", "40", "60"):
        return MyopicHeuristic("human" if key.startswith("hf") else "agv", float(key[3:]))
    if key == "greedy":
        return GreedyNearestPolicy()
    if key == "hold":
        return HoldPolicy()
    if key == "neuradp":
        from app.policies.neuradp.policy import NeurADPPolicy

        return NeurADPPolicy.from_model(**kwargs)
    raise UnknownPolicy(f"unknown policy {name!r}: use one of {', '.join(policy_names())}")
