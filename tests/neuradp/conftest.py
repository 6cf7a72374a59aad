"""Fixtures for the NeurADP tests: the baseline warehouse, random value networks, a short day's epoch states
(``tiny``, the one-hour warehouse, comes from tests/conftest.py)."""

from __future__ import annotations

from collections.abc import Callable

import pytest
import torch

from app.domain.params import BASELINE
from app.domain.warehouse import Warehouse
from app.policies.base import Decision, EpochState
from app.policies.neuradp.model import ModelConfig, ValueNet
from app.policies.neuradp.policy import NeurADPPolicy
from sim_client.arrivals import OrderGenerator
from sim_client.fleet import generate_fleet
from sim_client.simulator import simulate_day


@pytest.fixture(scope="session")
def baseline() -> Warehouse:
    """The baseline scenario's warehouse (the tests only read it)."""
    return Warehouse.from_scenario(BASELINE)


def _random_net(wh: Warehouse, seed: int = 0) -> ValueNet:
    torch.manual_seed(seed)
    net = ValueNet(ModelConfig.for_warehouse(wh))
    torch.nn.init.normal_(net.mlp[-1].weight, std=0.5)
    return net.eval()


@pytest.fixture(scope="session")
def random_net() -> Callable[..., ValueNet]:
    """Builds a value network with a non-zero output layer (a fresh one outputs 0 everywhere)."""
    return _random_net


def _epochs_of_a_day(wh: Warehouse, day: int, horizon_minutes: float, keep: Callable[[int], bool]) -> list[EpochState]:
    """The epoch states ``keep(epoch)`` selects of ``day`` (order seed 0, generated fleet), played by an
    untrained NeurADP on ``wh`` cut to ``horizon_minutes``."""
    seen: list[EpochState] = []
    inner = NeurADPPolicy(ValueNet(ModelConfig.for_warehouse(wh)).eval())

    class Grab:
        name = "grab"

        def decide(self, state: EpochState) -> Decision:
            if keep(state.epoch):
                seen.append(state)
            return inner.decide(state)

    short = Warehouse.from_scenario(wh.scenario.replace(horizon_minutes=horizon_minutes))
    simulate_day(short, Grab(), OrderGenerator(wh.scenario, 0).day(day), generate_fleet(wh, 0, day), day=day)  # type: ignore[arg-type]
    return seen


@pytest.fixture(scope="session")
def epochs_of_a_day() -> Callable[..., list[EpochState]]:
    """Simulated epoch states of a short day (see :func:`_epochs_of_a_day`)."""
    return _epochs_of_a_day
