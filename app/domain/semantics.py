"""How the simulated floor is played: named switches, one per rule in which the project's
simulator and the authors' differ (``../shared/data/authors-sensitivity/README.md``).

There is one implementation of the floor (:mod:`app.domain.dynamics`,
:mod:`app.domain.feasibility`, the policies); each switch below changes one rule of it,
and the service and the simulator read the same switches from the scenario
(``Scenario.semantics``). Two presets:

* ``project`` (the default): the project's own rules, literally executable by a WMS;
* ``authors``: the authors' simulator, rule for rule (for fidelity checks against the
  paper's figures; see ``benchmarks/fidelity.py``).

A scenario file sets ``semantics = "authors"`` (or ``"project"``), or a table
``[semantics]`` with ``preset = "authors"`` and any switch overridden, e.g.
``idle_tie = "stay-first"``. Unknown names or switches raise :class:`SemanticsError`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

IDLE_TIES = ("stay-first", "charge-first")


class SemanticsError(ValueError):
    """Semantics that cannot be used (unknown preset, switch or value)."""


@dataclass(frozen=True)
class Semantics:
    """The switches (README rule numbers in brackets); defaults: the project's own rules."""

    #: preset the switches started from ("project", "authors"; "custom" once one is overridden)
    name: str = "project"
    #: [1] an idle AGV standing at a charger charges: hold is not offered there (the answer says ``charge``)
    charge_at_charger: bool = True
    #: [2] a worker that reaches a node of its path exactly at the epoch's end is already on the
    #: next edge of its path (its next decision starts from the node after it; it cannot turn round)
    next_edge_at_boundary: bool = False
    #: [3] a batch must be dropped off before the end of the day (horizon + 1 minute), and nothing
    #: delivered later counts; off: workers finish their routes after the horizon, deadlines decide
    dropoff_before_day_end: bool = False
    #: [4] the authors' battery rule for batches: the battery covers the route, the wait at the
    #: drop-off until the next decision epoch and the trip to the nearest charger (off: the route and
    #: the trip only). The hold rule (an idle AGV holds only if it could still reach a charger after
    #: one more epoch, else it is told to charge) holds either way: nothing else keeps batteries >= 0.
    battery_rule: bool = True
    #: [5] the ILP's delay term counts the minutes to the worker's next node twice (an artefact of
    #: the authors' code: minutes to the drop-off plus the time to the next node again)
    doubled_delay: bool = False
    #: [6] a worker reaching a node picks up every order of its route waiting there (off: only the
    #: orders at the head of its route)
    pick_all_at_node: bool = True
    #: [7] equal-time routes: the first permutation of the *set* of pick-up nodes (Python's set
    #: order, as the authors' code) with the strictly earliest drop-off (off: the first permutation
    #: of ``old pending + new orders`` in lexicographic order)
    node_set_route_tie: bool = False
    #: Myopic-ILP: an idle AGV's stay and charge tie (both score 0 in the authors' model);
    #: "charge-first" charges (opportunity charging), "stay-first" holds
    idle_tie: str = "charge-first"

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name == "name":
                if not isinstance(v, str) or not v:
                    raise SemanticsError(f"semantics: name must be a non-empty string, got {v!r}")
            elif f.name == "idle_tie":
                if v not in IDLE_TIES:
                    raise SemanticsError(f"semantics: idle_tie must be one of {', '.join(IDLE_TIES)}, got {v!r}")
            elif not isinstance(v, bool):
                raise SemanticsError(f"semantics: {f.name} must be true or false, got {v!r}")

    @property
    def day_end(self) -> float:
        """Minutes after the horizon by which a batch must be dropped off (rule 3): 1 (the authors' minute 1,441)."""
        return 1.0

    def replace(self, **changes: Any) -> Semantics:
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def of(cls, spec: Semantics | str | Mapping[str, Any] | None) -> Semantics:
        """A preset by name, or a mapping of switches (``preset`` names the base), or a Semantics."""
        if spec is None:
            return PROJECT
        if isinstance(spec, Semantics):
            return spec
        if isinstance(spec, str):
            if spec not in SEMANTICS:
                raise SemanticsError(f"unknown semantics {spec!r}: use one of {', '.join(SEMANTICS)}")
            return SEMANTICS[spec]
        if isinstance(spec, Mapping):
            data = dict(spec)
            base_name = data.pop("preset", None)
            base = cls.of(str(base_name)) if base_name is not None else SEMANTICS.get(str(data.get("name")), PROJECT)
            known = {f.name for f in dataclasses.fields(cls)}
            unknown = sorted(set(data) - known)
            if unknown:
                raise SemanticsError(
                    f"semantics: unknown switch(es) {', '.join(unknown)} (known: {', '.join(sorted(known))})"
                )
            out = dataclasses.replace(base, **data)
            if "name" not in data and out != base:
                out = dataclasses.replace(out, name="custom")
            return out
        raise SemanticsError(f"semantics must be a preset name or a table of switches, got {spec!r}")


PROJECT = Semantics()
AUTHORS = Semantics(
    name="authors",
    charge_at_charger=True,
    next_edge_at_boundary=True,
    dropoff_before_day_end=True,
    battery_rule=True,
    doubled_delay=True,
    pick_all_at_node=True,
    node_set_route_tie=True,
    idle_tie="stay-first",
)
SEMANTICS: dict[str, Semantics] = {"project": PROJECT, "authors": AUTHORS}

__all__ = ["AUTHORS", "IDLE_TIES", "PROJECT", "SEMANTICS", "Semantics", "SemanticsError"]
