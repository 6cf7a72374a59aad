"""Fixtures for the NeurADP tests: a tiny warehouse (one hour, one human and one AGV)."""

from __future__ import annotations

from collections.abc import Callable

import pytest
import torch

from app.domain.params import BASELINE
from app.domain.warehouse import Warehouse
from app.policies.neuradp.model import ModelConfig, ValueNet


@pytest.fixture(scope="session")
def tiny() -> Warehouse:
    return Warehouse.from_scenario(BASELINE.replace(name="tiny", humans=1, agvs=1, horizon_minutes=60.0))


@pytest.fixture(scope="session")
def baseline() -> Warehouse:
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
