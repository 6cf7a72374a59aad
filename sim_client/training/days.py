"""Where training and evaluation days come from: the order generator, or a recorded history.

Generated (the default): training day d is day index ``TRAIN_DAY_BASE + d`` of the
scenario's order generator (seed = the demand pattern) and evaluation day k is
``EVAL_DAY_BASE + k``; test days (0..499,999; in practice 0..N-1) are never used.

Recorded (``--orders history.csv``, the replay's CSV formats): the file's days sorted by
their day number (with ``--orders-days A-B`` only the days numbered A to B, e.g. to keep a
history's test days out of training); the last ``eval_days`` of them are held out for
evaluation and model selection, training cycles through the others (day d of training = the
``d mod n_train``-th training day). Starting fleets come from ``--fleet`` (one per
recorded day, by position, as in a replay) or are generated from the seed and day number.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from app.domain.model import Order, Worker
from app.domain.warehouse import Warehouse
from sim_client.arrivals import OrderGenerator
from sim_client.fleet import generate_fleet, load_fleets
from sim_client.orders_io import read_orders
from sim_client.simulator import simulate_day
from sim_client.spec import EVAL_DAY_BASE, TRAIN_DAY_BASE

Day = tuple[int, list[list[Order]], list[Worker]]


@dataclass
class DaySplit:
    """Day ids used for training and for evaluation, and where they come from."""

    source: str
    train_ids: list[int]
    eval_ids: list[int]


class TrainingDays:
    """Training and held-out evaluation days of one warehouse (generated or recorded)."""

    def __init__(
        self,
        wh: Warehouse,
        *,
        seed: int,
        eval_days: int,
        orders_file: str | None = None,
        columns: Mapping[str, str] | None = None,
        fleet_file: str | None = None,
        day_range: tuple[int, int] | None = None,
    ) -> None:
        self.wh = wh
        self.seed = seed
        self.n_eval = eval_days
        self.orders_file = orders_file
        self._gen = OrderGenerator(wh.scenario, seed)
        self._recorded: dict[int, list[list[Order]]] | None = None
        self._fleets: list[list[Worker]] | None = None
        self._position: dict[int, int] = {}
        if orders_file is not None:
            self._recorded = read_orders(orders_file, wh, columns)
            every = sorted(self._recorded)
            self._position = {d: i for i, d in enumerate(every)}  # a day's fleet: its position in the whole file
            ids = every if day_range is None else [d for d in every if day_range[0] <= d <= day_range[1]]
            within = "" if day_range is None else f" within days {day_range[0]}-{day_range[1]}"
            if len(ids) < eval_days + 1:
                raise ValueError(
                    f"orders file {orders_file}: {len(ids)} day(s){within}, but {eval_days} are held out for "
                    "evaluation and at least one more is needed for training (lower eval_days)"
                )
            self._train_ids = ids[: len(ids) - eval_days]
            self._eval_ids = ids[len(ids) - eval_days :]
        elif day_range is not None:
            raise ValueError("a day range selects recorded days: it needs an orders file")
        if fleet_file is not None:
            self._fleets = load_fleets(fleet_file, wh)

    @property
    def recorded(self) -> bool:
        return self._recorded is not None

    def train_id(self, d: int) -> int:
        """The day id of training day ``d`` (0-based count of days trained)."""
        if self._recorded is None:
            return TRAIN_DAY_BASE + d
        return self._train_ids[d % len(self._train_ids)]

    def train_ids(self, days: int) -> list[int]:
        """The distinct day ids that ``days`` training days play, in order (a recorded history cycles)."""
        return list(dict.fromkeys(self.train_id(d) for d in range(days)))

    def eval_ids(self) -> list[int]:
        if self._recorded is None:
            return [EVAL_DAY_BASE + k for k in range(self.n_eval)]
        return list(self._eval_ids)

    def get(self, day: int) -> Day:
        """(day id, orders per epoch, starting fleet) of a day id."""
        epochs = self._gen.day(day) if self._recorded is None else self._recorded[day]
        if self._fleets is not None:
            pos = self._position.get(day, day)
            fleet = self._fleets[pos % len(self._fleets)]
        else:
            fleet = generate_fleet(self.wh, self.seed, day)
        return day, epochs, fleet

    def play(self, policy: Any, ids: list[int]) -> tuple[list[int], list[int]]:
        """Orders filled by ``policy`` and orders seen on each of the day ids ``ids``, in order."""
        filled, seen = [], []
        for day_id in ids:
            day, epochs, fleet = self.get(day_id)
            r = simulate_day(self.wh, policy, epochs, fleet, day=day)
            filled.append(r.filled)
            seen.append(r.seen)
        return filled, seen

    def split(self, days_trained: int) -> DaySplit:
        if self._recorded is None:
            return DaySplit("generated", [TRAIN_DAY_BASE, TRAIN_DAY_BASE + max(0, days_trained - 1)], self.eval_ids())
        return DaySplit(f"recorded:{self.orders_file}", list(self._train_ids), self.eval_ids())
