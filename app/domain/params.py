"""Scenario parameters: one validated object, the paper's baseline by default, named presets.

Every field is documented below; :func:`scenario` returns a preset by name, and
:meth:`Scenario.from_file` reads TOML or JSON (a ``preset`` key may name the base that the
other keys override). Bad values raise :class:`ScenarioError` naming the field.

:class:`Disruptions` (``Scenario.disruptions``, a ``[disruptions]`` table in a scenario file)
describes how the simulated floor departs from the plan: noisy edge times, pauses, AGV faults,
breaks, cancelled orders. Only the simulator's floor reads it (``sim_client/floor.py``): the
service and the NeurADP model key never see it.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from app.domain.layout import PRESET_NAMES as LAYOUT_PRESETS
from app.domain.semantics import PROJECT, Semantics, SemanticsError


class ScenarioError(ValueError):
    """Scenario parameters that cannot be used."""


@dataclass(frozen=True)
class Disruptions:
    """How the simulated floor departs from the plan (``sim_client/floor.py`` plays it; defaults: none).

    Everything is drawn from the day (scenario, seed, day): the same day gets the same floor.
    The service is told only what a WMS would report (positions, ``status``, ``cancelled``).
    """

    #: lognormal sigma of the minutes of each edge a human enters (factor exp(sigma*Z - sigma^2/2): mean 1)
    human_edge_sigma: float = 0.0
    #: the same for AGVs
    agv_edge_sigma: float = 0.0
    #: probability per human per epoch that it pauses (stands still) during the epoch
    human_pause_probability: float = 0.0
    #: the same for AGVs (a paused AGV drains ``battery_drain`` %/min standing)
    agv_pause_probability: float = 0.0
    #: (min, max) minutes of a pause, uniform; at most one epoch
    pause_minutes: tuple[float, float] = (1.0, 4.0)
    #: AGV faults per day in the whole AGV fleet, each on an AGV drawn at random (status ``offline``)
    agv_faults_per_day: int = 0
    #: minutes an AGV fault lasts, from the start of the epoch it begins in
    agv_fault_minutes: float = 60.0
    #: breaks per human per day (status ``break``)
    breaks_per_human: int = 0
    #: minutes a break lasts, from the start of the epoch it begins in
    human_break_minutes: float = 30.0
    #: share of orders cancelled (0..1), each at a uniformly random minute between its arrival and its deadline
    cancel_share: float = 0.0

    def __post_init__(self) -> None:
        def bad(field_name: str, why: str) -> ScenarioError:
            return ScenarioError(f"disruptions: {field_name} {why}")

        def num(f: str, v: object) -> float:
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
                raise bad(f, f"must be a finite number, got {v!r}")
            return float(v)

        for f in ("human_edge_sigma", "agv_edge_sigma"):
            v = num(f, getattr(self, f))
            if not 0.0 <= v <= MAX_EDGE_SIGMA:
                raise bad(f, f"must lie in [0, {MAX_EDGE_SIGMA:g}], got {getattr(self, f)!r}")
            object.__setattr__(self, f, v)
        for f in ("human_pause_probability", "agv_pause_probability", "cancel_share"):
            v = num(f, getattr(self, f))
            if not 0.0 <= v <= 1.0:
                raise bad(f, f"must lie in [0, 1], got {getattr(self, f)!r}")
            object.__setattr__(self, f, v)
        pm = self.pause_minutes
        if isinstance(pm, (str, bytes)) or not isinstance(pm, (list, tuple)) or len(pm) != 2:
            raise bad("pause_minutes", f"must be [min, max] minutes, got {pm!r}")
        lo, hi = num("pause_minutes", pm[0]), num("pause_minutes", pm[1])
        if not 0.0 < lo <= hi:
            raise bad("pause_minutes", f"must be [min, max] with 0 < min <= max, got {list(pm)!r}")
        object.__setattr__(self, "pause_minutes", (lo, hi))
        for f in ("agv_faults_per_day", "breaks_per_human"):
            v = getattr(self, f)
            if isinstance(v, float) and v.is_integer():
                v = int(v)
            if not isinstance(v, int) or isinstance(v, bool) or not 0 <= v <= MAX_EVENTS_PER_DAY:
                raise bad(f, f"must be an integer in [0, {MAX_EVENTS_PER_DAY}], got {v!r}")
            object.__setattr__(self, f, v)
        for f in ("agv_fault_minutes", "human_break_minutes"):
            v = num(f, getattr(self, f))
            if not 0.0 < v <= MAX_OUTAGE_MINUTES:
                why = f"must be a positive number of minutes up to {MAX_OUTAGE_MINUTES:g}, got {getattr(self, f)!r}"
                raise bad(f, why)
            object.__setattr__(self, f, v)

    @property
    def active(self) -> bool:
        """Whether the floor departs from the plan at all."""
        return bool(
            self.human_edge_sigma
            or self.agv_edge_sigma
            or self.human_pause_probability
            or self.agv_pause_probability
            or self.agv_faults_per_day
            or self.breaks_per_human
            or self.cancel_share
        )

    def replace(self, **changes: Any) -> Disruptions:
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["pause_minutes"] = list(self.pause_minutes)
        return d

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], base: Disruptions | None = None) -> Disruptions:
        """A ``[disruptions]`` table; its keys override ``base`` (default: no disruption). Unknown keys are refused."""
        if not isinstance(data, Mapping):
            raise ScenarioError(f"disruptions: must be a table of parameters, got {type(data).__name__}")
        known = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(str(k) for k in data if k not in known)
        if unknown:
            raise ScenarioError(f"disruptions: unknown key(s) {', '.join(unknown)} (known: {', '.join(known)})")
        return dataclasses.replace(base or cls(), **dict(data))


#: bounds of the disruption parameters (beyond them the floor is no longer a warehouse floor)
MAX_EDGE_SIGMA = 3.0
MAX_EVENTS_PER_DAY = 1000
MAX_OUTAGE_MINUTES = 10080.0


#: the battery reserve (%) of a served warehouse whose definition names none, and of the ``baseline-disrupted``
#: preset: the smallest reserve of those measured (0, 0.5, 1, 2 %) that kept every AGV above 0 % over 50 days of that
#: preset for every policy (docs/results.md, "The real floor"; with 1 % one AGV reached -0.01 % under NeurADP on one
#: day, with 0.5 % AGVs ran flat under Myopic-ILP on 4 of the 50 days). The paper's nominal presets keep 0.
DEFAULT_BATTERY_RESERVE = 2.0


def _is_num(v: object) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


@dataclass(frozen=True)
class Scenario:
    """Everything that defines a simulated warehouse day (defaults: the paper's baseline)."""

    name: str = "baseline"
    #: layout preset name or path to a JSON layout file
    layout: str = "grid-10x10"
    #: fleet composition
    humans: int = 5
    agvs: int = 5
    #: orders a worker can carry at once
    human_capacity: int = 2
    agv_capacity: int = 2
    #: minutes per edge unit, per kind
    human_edge_minutes: float = 0.5
    agv_edge_minutes: float = 0.5
    #: decision epoch length and horizon, minutes
    epoch_minutes: float = 5.0
    horizon_minutes: float = 1440.0
    #: deadline = arrival + max_delay (minutes)
    max_delay: float = 15.0
    #: AGV battery drain (% per minute when not charging) and charging rate (% per minute)
    battery_drain: float = 0.5
    charge_rate: float = 5.0
    #: share of orders only humans may pick (0..1)
    human_only_share: float = 0.0
    #: scale of the Beta(5,2) arrival profile (mean orders per epoch at density 1)
    arrival_multiplier: float = 5.0
    #: "sampled" (the authors' histogram method, the paper's numbers) or "exact" (smooth Beta pdf)
    arrival_profile: str = "sampled"
    #: seed of the sampled profile's Beta draws; 172 gives the authors' daily volume (see sim_client/arrivals.py)
    profile_seed: int = 172
    #: beta of the immediate reward beta*orders - minutes to drop-off; None = max_delay * max capacity
    reward_beta: float | None = None
    #: how the floor is played: "project" (default) or "authors" (the authors' simulator), or a
    #: table of switches (see app/domain/semantics.py); a name or mapping is turned into Semantics
    semantics: Semantics = PROJECT
    #: AGV battery (%) kept on top of the battery rule (app/domain/feasibility.py): room for a floor
    #: slower than nominal; not part of what a NeurADP model is matched on
    battery_reserve: float = 0.0
    #: how the simulated floor departs from the plan (None: it follows the plan exactly); a mapping is
    #: turned into Disruptions. The simulator's floor only: not a service parameter, not in a model's key
    disruptions: Disruptions | None = None
    description: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        self._coerce_tables()
        self._check_fleet()
        self._check_numbers()
        self._check_choices()

    def _bad(self, field_name: str, why: str) -> ScenarioError:
        return ScenarioError(f"scenario {self.name!r}: {field_name} {why}")

    def _coerce_tables(self) -> None:
        """``semantics`` (a name or mapping) as Semantics, ``disruptions`` (a mapping) as Disruptions."""
        try:
            object.__setattr__(self, "semantics", Semantics.of(self.semantics))
        except SemanticsError as exc:
            raise ScenarioError(f"scenario {self.name!r}: {exc}") from None
        if isinstance(self.disruptions, Mapping):
            try:
                object.__setattr__(self, "disruptions", Disruptions.from_dict(self.disruptions))
            except ScenarioError as exc:
                raise ScenarioError(f"scenario {self.name!r}: {exc}") from None
        elif self.disruptions is not None and not isinstance(self.disruptions, Disruptions):
            raise self._bad("disruptions", f"must be a table of disruption parameters, got {self.disruptions!r}")

    def _check_fleet(self) -> None:
        """The fleet's sizes and capacities."""
        bad = self._bad
        for f in ("humans", "agvs", "human_capacity", "agv_capacity", "profile_seed"):
            v = getattr(self, f)
            if not isinstance(v, int) or isinstance(v, bool) or v < 0:
                raise bad(f, f"must be a non-negative integer, got {v!r}")
        if self.humans + self.agvs == 0:
            raise bad("humans/agvs", "must give at least one worker")
        if self.humans and self.human_capacity < 1:
            raise bad("human_capacity", f"must be at least 1, got {self.human_capacity}")
        if self.agvs and self.agv_capacity < 1:
            raise bad("agv_capacity", f"must be at least 1, got {self.agv_capacity}")
        if max(self.human_capacity, self.agv_capacity) > 5:
            raise bad("capacity", "above 5 is not supported (feasibility checks every pick-up order)")

    def _check_numbers(self) -> None:
        """The minutes, rates and shares."""
        bad = self._bad
        for f in (
            "human_edge_minutes",
            "agv_edge_minutes",
            "epoch_minutes",
            "horizon_minutes",
            "max_delay",
            "charge_rate",
            "arrival_multiplier",
        ):
            v = getattr(self, f)
            if not _is_num(v) or not math.isfinite(v) or v <= 0:
                raise bad(f, f"must be a positive number, got {v!r}")
        if not _is_num(self.battery_drain) or not math.isfinite(self.battery_drain) or self.battery_drain < 0:
            raise bad("battery_drain", f"must be a non-negative number, got {self.battery_drain!r}")
        if not _is_num(self.battery_reserve) or not 0.0 <= self.battery_reserve <= 100.0:
            raise bad("battery_reserve", f"must be a % in 0..100, got {self.battery_reserve!r}")
        if not _is_num(self.human_only_share) or not 0.0 <= self.human_only_share <= 1.0:
            raise bad("human_only_share", f"must lie in [0, 1], got {self.human_only_share!r}")
        if self.horizon_minutes < self.epoch_minutes:
            raise bad("horizon_minutes", "must be at least one epoch long")
        ratio = self.horizon_minutes / self.epoch_minutes
        if abs(ratio - round(ratio)) > 1e-9:
            raise bad("horizon_minutes", f"must be a whole number of epochs ({self.epoch_minutes} min)")

    def _check_choices(self) -> None:
        """The arrival profile, reward beta, layout and disruptions' pauses."""
        bad = self._bad
        if self.arrival_profile not in ("sampled", "exact"):
            raise bad("arrival_profile", f"must be 'sampled' or 'exact', got {self.arrival_profile!r}")
        if self.reward_beta is not None and not (
            _is_num(self.reward_beta) and math.isfinite(self.reward_beta) and self.reward_beta > 0
        ):
            raise bad("reward_beta", f"must be a positive number, got {self.reward_beta!r}")
        if not isinstance(self.layout, str) or not self.layout:
            raise bad("layout", "must be a preset name or a JSON file path")
        if self.disruptions is not None and self.disruptions.pause_minutes[1] > self.epoch_minutes:
            raise bad(
                "disruptions: pause_minutes",
                f"must not exceed one epoch ({self.epoch_minutes:g} min), got {list(self.disruptions.pause_minutes)!r}",
            )

    # ------------------------------------------------------------------ derived
    @property
    def epochs(self) -> int:
        return round(self.horizon_minutes / self.epoch_minutes)

    @property
    def workers(self) -> int:
        return self.humans + self.agvs

    @property
    def beta(self) -> float:
        """The immediate-reward weight of one order (paper: max delay x max capacity)."""
        if self.reward_beta is not None:
            return self.reward_beta
        return self.max_delay * max(self.human_capacity if self.humans else 0, self.agv_capacity if self.agvs else 0)

    def replace(self, **changes: Any) -> Scenario:
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """The fields as plain data; ``disruptions`` only when set (a floor without them keeps the dict it had)."""
        d = dataclasses.asdict(self)
        if self.disruptions is None:
            d.pop("disruptions")
        else:
            d["disruptions"] = self.disruptions.to_dict()
        return d

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Scenario:
        data = dict(data)
        base_name = data.pop("preset", None)
        base = scenario(str(base_name)) if base_name else cls()
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ScenarioError(f"scenario: unknown field(s) {', '.join(unknown)}")
        if data.get("disruptions") is not None:  # a table overrides the base's disruptions key by key
            name = data.get("name", base.name)
            try:
                data["disruptions"] = Disruptions.from_dict(data["disruptions"], base.disruptions)
            except ScenarioError as exc:
                raise ScenarioError(f"scenario {name!r}: {exc}") from None
        for k in ("humans", "agvs", "human_capacity", "agv_capacity"):
            if k in data and isinstance(data[k], float) and data[k].is_integer():
                data[k] = int(data[k])
        try:
            return dataclasses.replace(base, **data)
        except TypeError as exc:
            raise ScenarioError(f"scenario: {exc}") from None

    @classmethod
    def from_file(cls, path: str | Path) -> Scenario:
        p = Path(path)
        try:
            text = p.read_text()
        except OSError as exc:
            raise ScenarioError(f"scenario file {p}: cannot be read ({exc.strerror})") from None
        try:
            data = tomllib.loads(text) if p.suffix.lower() == ".toml" else json.loads(text)
        except (tomllib.TOMLDecodeError, json.JSONDecodeError) as exc:
            raise ScenarioError(f"scenario file {p}: cannot be parsed ({exc})") from None
        if not isinstance(data, dict):
            raise ScenarioError(f"scenario file {p}: must hold a table/object of parameters")
        data.setdefault("name", p.stem)
        return cls.from_dict(data)


BASELINE = Scenario(
    description="The paper's baseline: 5 humans + 5 AGVs, capacity 2, max delay 15 min, 0.5 min per edge."
)

#: Every row of the paper's sensitivity tables, by name.
PRESETS: dict[str, Scenario] = {
    "baseline": BASELINE,
    "workers-10h-0a": BASELINE.replace(name="workers-10h-0a", humans=10, agvs=0, description="10 humans, 0 AGVs"),
    "workers-0h-10a": BASELINE.replace(name="workers-0h-10a", humans=0, agvs=10, description="0 humans, 10 AGVs"),
    "speed-h0.5-a1": BASELINE.replace(
        name="speed-h0.5-a1", agv_edge_minutes=1.0, description="humans 0.5 min, AGVs 1 min per edge"
    ),
    "speed-h1-a0.5": BASELINE.replace(
        name="speed-h1-a0.5", human_edge_minutes=1.0, description="humans 1 min, AGVs 0.5 min per edge"
    ),
    "delay-10": BASELINE.replace(name="delay-10", max_delay=10.0, description="max delay 10 min"),
    "delay-15": BASELINE.replace(name="delay-15", description="max delay 15 min (the baseline)"),
    "delay-20": BASELINE.replace(name="delay-20", max_delay=20.0, description="max delay 20 min"),
    "capacity-a2-h3": BASELINE.replace(name="capacity-a2-h3", human_capacity=3, description="capacity AGV 2, human 3"),
    "capacity-a3-h2": BASELINE.replace(name="capacity-a3-h2", agv_capacity=3, description="capacity AGV 3, human 2"),
    "human-only-0": BASELINE.replace(name="human-only-0", description="0 % human-only orders (the baseline)"),
    "human-only-20": BASELINE.replace(name="human-only-20", human_only_share=0.2, description="20 % human-only orders"),
    "human-only-40": BASELINE.replace(name="human-only-40", human_only_share=0.4, description="40 % human-only orders"),
    "corridors": BASELINE.replace(
        name="corridors", layout="corridors-9x20", description="the baseline fleet on the paper's 9x20 corridor layout"
    ),
    # 10x the paper's warehouse: 5x / 10x the fleet, 10x / 20x the orders
    "scale-50x100": BASELINE.replace(
        name="scale-50x100",
        layout="grid-20x20",
        humans=25,
        agvs=25,
        arrival_multiplier=50.0,
        description="25 humans + 25 AGVs, about 100 orders per epoch (10x), 20x20 grid with 3 drop-offs and 4 chargers",
    ),
    "scale-100x200": BASELINE.replace(
        name="scale-100x200",
        layout="grid-30x30",
        humans=50,
        agvs=50,
        arrival_multiplier=100.0,
        description="50 humans + 50 AGVs, about 200 orders per epoch (20x), 30x30 grid with 5 drop-offs and 6 chargers",
    ),
}
#: the baseline on a floor that departs from the plan: noisy edges, pauses, an AGV fault,
#: breaks, cancellations
PRESETS["baseline-disrupted"] = BASELINE.replace(
    name="baseline-disrupted",
    battery_reserve=DEFAULT_BATTERY_RESERVE,
    disruptions=Disruptions(
        human_edge_sigma=0.25,
        agv_edge_sigma=0.06,
        human_pause_probability=0.05,
        pause_minutes=(1.0, 4.0),
        agv_faults_per_day=1,
        agv_fault_minutes=60.0,
        breaks_per_human=1,
        human_break_minutes=30.0,
        cancel_share=0.01,
    ),
    description="the baseline on a disrupted floor: edge times sigma 0.25 humans / 0.06 AGVs, 5 % pauses of 1-4 min "
    "(humans), one 60-min AGV fault and one 30-min break per human a day, 1 % of orders cancelled; the service's "
    "default battery reserve",
)


def scenario(spec: str) -> Scenario:
    """A preset by name, or a TOML/JSON scenario file path."""
    if spec in PRESETS:
        return PRESETS[spec]
    p = Path(spec)
    if p.suffix.lower() in (".toml", ".json"):
        return Scenario.from_file(p)
    raise ScenarioError(f"unknown scenario {spec!r}: use one of {', '.join(PRESETS)} or a .toml/.json file")


__all__ = ["BASELINE", "LAYOUT_PRESETS", "PRESETS", "Disruptions", "Scenario", "ScenarioError", "scenario"]
