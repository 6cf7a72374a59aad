"""What defines a replay (:class:`ReplaySpec`) and the days it plays (:class:`DaySource`).

Seed convention: ``seed`` picks the order generator (arrival profile and per-epoch
location weights: the warehouse's demand pattern); a day index picks the day. Test days
are day indices 0..499,999 (a replay of ``--days N`` uses ``first_day .. first_day+N-1``,
default from 0); training uses day indices from 1,000,000 up and its held-out evaluation
(model selection) days start at 500,000, so training never sees a test day.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from app.domain.model import Order, Worker
from app.domain.params import Scenario
from app.domain.warehouse import Warehouse
from app.policies.base import Policy
from sim_client.arrivals import OrderGenerator
from sim_client.fleet import generate_fleet, load_fleets
from sim_client.orders_io import read_orders
from sim_client.transports import Transport

TRAIN_DAY_BASE = 1_000_000
EVAL_DAY_BASE = 500_000
#: generated test days are day indices below this (the evaluation days start there)
TEST_DAY_LIMIT = EVAL_DAY_BASE

#: builds the decision maker of one day: (policy name, warehouse, day) -> Policy
DispatcherFactory = Callable[[str, Warehouse, int], Policy]


@dataclass
class ReplaySpec:
    """Everything that defines a replay (picklable, so days can run in worker processes)."""

    scenario: Scenario
    policies: list[str]
    days: int
    seed: int = 0
    first_day: int = 0
    orders_file: str | None = None
    fleet_file: str | None = None
    columns: dict[str, str] = field(default_factory=dict)
    policy_kwargs: dict[str, dict[str, Any]] = field(default_factory=dict)
    #: direct (policy objects in this process), embedded (the service app in-process) or http; a name is taken too
    transport: Transport = Transport.direct
    url: str | None = None

    def __post_init__(self) -> None:
        self.transport = Transport(self.transport)


class DaySource:
    """The orders and starting fleet of each replayed day (generated or read from files)."""

    def __init__(self, spec: ReplaySpec) -> None:
        self.spec = spec
        self.wh = Warehouse.from_scenario(spec.scenario)
        self._recorded: dict[int, list[list[Order]]] | None = None
        self._day_keys: list[int] = []
        if spec.orders_file:
            self._recorded = read_orders(spec.orders_file, self.wh, spec.columns)
            self._day_keys = sorted(self._recorded)
            if spec.days > len(self._day_keys):
                raise ValueError(f"--days {spec.days}: the orders file holds only {len(self._day_keys)} day(s)")
        self._fleets = load_fleets(spec.fleet_file, self.wh) if spec.fleet_file else None
        self._gen = OrderGenerator(spec.scenario, spec.seed)

    def day_ids(self) -> list[int]:
        if self._recorded is not None:
            return self._day_keys[: self.spec.days]
        return list(range(self.spec.first_day, self.spec.first_day + self.spec.days))

    def day(self, i: int) -> tuple[int, list[list[Order]], list[Worker]]:
        """The ``i``-th replayed day: (day id, orders per epoch, starting fleet)."""
        day = self.day_ids()[i]
        epochs = self._recorded[day] if self._recorded is not None else self._gen.day(day)
        if self._fleets is not None:
            fleet = self._fleets[i % len(self._fleets)]
        else:
            fleet = generate_fleet(self.wh, self.spec.seed, day)
        return day, epochs, fleet
