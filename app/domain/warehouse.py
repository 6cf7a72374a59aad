"""A warehouse = a layout + scenario parameters, with per-kind travel-time tables.

This is the one implementation of travel times used by feasibility, movement, the
simulator and the service.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from app.domain.layout import Layout, LayoutError, load_layout
from app.domain.model import WorkerKind
from app.domain.params import Scenario


@dataclass(frozen=True)
class Warehouse:
    layout: Layout
    scenario: Scenario
    minutes: dict[WorkerKind, np.ndarray] = field(init=False, repr=False)
    edge_minutes: dict[WorkerKind, float] = field(init=False, repr=False)
    to_charger_minutes: dict[WorkerKind, np.ndarray] = field(init=False, repr=False)
    #: per kind and node: minutes to the nearest drop-off (where a route from that node ends)
    to_dropoff_minutes: dict[WorkerKind, np.ndarray] = field(init=False, repr=False)
    #: per node: AGV minutes from its nearest drop-off to that drop-off's nearest charger
    drop_to_charger_minutes: np.ndarray = field(init=False, repr=False)
    #: per node: whether it is a drop-off, and the drop-off nearest to it (lists, for the movement loop)
    is_dropoff: list[bool] = field(init=False, repr=False)
    dropoff_of: list[int] = field(init=False, repr=False)
    next_hop_list: list[list[int]] = field(init=False, repr=False)
    edge_length: dict[tuple[int, int], float] = field(init=False, repr=False)
    #: ``minutes`` and ``to_dropoff_minutes`` stacked by kind (index 0: human, 1: AGV; the dicts' arrays are
    #: views of these), for computations over workers of both kinds at once
    minutes_by_kind: np.ndarray = field(init=False, repr=False)
    to_dropoff_by_kind: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        sc, lay = self.scenario, self.layout
        if sc.agvs > 0 and not lay.chargers:
            raise LayoutError(f"layout {lay.name!r}: the fleet has AGVs but the layout has no charger")
        em = {WorkerKind.HUMAN: float(sc.human_edge_minutes), WorkerKind.AGV: float(sc.agv_edge_minutes)}
        object.__setattr__(self, "edge_minutes", em)
        kinds = (WorkerKind.HUMAN, WorkerKind.AGV)
        by_kind = np.stack([lay.distance * em[k] for k in kinds])
        drop_by_kind = np.stack([lay.to_dropoff * em[k] for k in kinds])
        object.__setattr__(self, "minutes_by_kind", by_kind)
        object.__setattr__(self, "to_dropoff_by_kind", drop_by_kind)
        object.__setattr__(self, "minutes", {k: by_kind[i] for i, k in enumerate(kinds)})
        object.__setattr__(self, "to_charger_minutes", {k: lay.to_charger * v for k, v in em.items()})
        object.__setattr__(self, "to_dropoff_minutes", {k: drop_by_kind[i] for i, k in enumerate(kinds)})
        object.__setattr__(self, "drop_to_charger_minutes", lay.to_charger[lay.nearest_dropoff] * em[WorkerKind.AGV])
        drops = set(lay.dropoffs)
        object.__setattr__(self, "is_dropoff", [i in drops for i in range(lay.n)])
        object.__setattr__(self, "dropoff_of", lay.nearest_dropoff.tolist())
        object.__setattr__(self, "next_hop_list", lay.next_hop.tolist())
        lengths: dict[tuple[int, int], float] = {}
        for a, b, length in lay.edges:
            lengths[(a, b)] = length
            lengths[(b, a)] = length
        object.__setattr__(self, "edge_length", lengths)

    def __reduce__(self) -> tuple[type[Warehouse], tuple[Layout, Scenario]]:
        """Pickled as its layout and scenario: every table is built again from them (the same numbers), so
        a pickle does not carry the tables twice (the per-kind dicts are views of the stacked arrays)."""
        return (Warehouse, (self.layout, self.scenario))

    @cached_property
    def dropoff_mask(self) -> np.ndarray:
        """Per node, whether it is a drop-off (``is_dropoff`` as a numpy array)."""
        return np.array(self.is_dropoff, dtype=bool)

    @classmethod
    def from_scenario(cls, scenario: Scenario) -> Warehouse:
        return cls(load_layout(scenario.layout), scenario)

    @property
    def dropoff(self) -> int:
        """The first drop-off (the only one on most layouts); see :meth:`dropoff_for`."""
        return self.layout.dropoff

    def dropoff_for(self, node: int) -> int:
        """The drop-off a route whose last pick-up is ``node`` ends at: the nearest one."""
        return self.dropoff_of[node]

    def capacity(self, kind: WorkerKind) -> int:
        return self.scenario.human_capacity if kind is WorkerKind.HUMAN else self.scenario.agv_capacity

    def travel(self, kind: WorkerKind, a: int, b: int) -> float:
        return float(self.minutes[kind][a, b])

    def charger_for(self, node: int) -> int:
        return int(self.layout.nearest_charger[node])

    def battery_to_charger(self, node: int) -> float:
        """Battery (%) an AGV at ``node`` needs to reach its nearest charger."""
        return float(self.scenario.battery_drain * self.to_charger_minutes[WorkerKind.AGV][node])
