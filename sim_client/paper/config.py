"""What ``sim_client paper`` runs: the paper's scenarios, policies and published figures, and the run's
configuration."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from app.domain.params import PRESETS, Scenario
from app.policies.registry import BENCHMARK_POLICIES
from app.settings import shipped_models_dir

REPO_ROOT = Path(__file__).resolve().parents[2]
MODELS_DIR = shipped_models_dir()
BOUND = "bound"
BOUND_VERSION = "trips-v1"
BEGIN = "<!-- paper:begin -->"
END = "<!-- paper:end -->"

#: the paper's scenarios, in the order of its tables
PAPER_SCENARIOS = (
    "baseline",
    "workers-10h-0a",
    "workers-0h-10a",
    "speed-h0.5-a1",
    "speed-h1-a0.5",
    "delay-10",
    "delay-20",
    "capacity-a2-h3",
    "capacity-a3-h2",
    "human-only-20",
    "human-only-40",
)
#: scenarios beside the paper's that --scenarios also takes by name (not part of 'all'): the real floor
FLOOR_SCENARIOS = ("baseline-disrupted",)
PAPER_POLICIES = ("neuradp", *BENCHMARK_POLICIES)
#: orders seen per day in the paper's tables (its 50 test days; every row replays the same days)
PAPER_SEEN = 2618.88
#: published orders filled, baseline, every policy
PAPER_BASELINE = {
    "neuradp": 2051.46,
    "myopic-ilp": 1966.66,
    "hf-20": 1946.02,
    "hf-40": 1944.92,
    "hf-60": 1942.28,
    "rf-20": 1918.80,
    "rf-40": 1919.08,
    "rf-60": 1918.06,
}
#: published orders filled per scenario: (NeurADP, Myopic-ILP, HF-20)
PAPER_ROWS = {
    "baseline": (2051.46, 1966.66, 1946.02),
    "workers-10h-0a": (2066.24, 2019.24, 2027.26),
    "workers-0h-10a": (2007.36, 1880.76, 1826.42),
    "speed-h0.5-a1": (1711.06, 1651.30, 1510.86),
    "speed-h1-a0.5": (1617.18, 1552.20, 1566.28),
    "delay-10": (1846.62, 1722.38, 1695.52),
    "delay-20": (2053.70, 1935.16, 1934.34),
    "capacity-a2-h3": (2284.18, 2140.88, 2125.10),
    "capacity-a3-h2": (2262.90, 2115.02, 2121.90),
    "human-only-20": (2038.86, 1960.06, 1899.70),
    "human-only-40": (2019.36, 1899.98, 1872.00),
}
#: published mean delivery minutes and mean AGV battery (baseline only)
PAPER_DELIVERY = {"neuradp": 8.43, "myopic-ilp": 9.51, "hf-20": 9.57}
PAPER_BATTERY = {"hf-20": 37.97, "rf-20": 30.83}


class PaperError(ValueError):
    """Arguments of ``sim_client paper`` that cannot be used."""


def paper_figures(scenario: str) -> dict[str, float]:
    """The paper's orders filled per policy for ``scenario`` (what it publishes)."""
    if scenario == "baseline":
        return dict(PAPER_BASELINE)
    row = PAPER_ROWS.get(scenario)
    return dict(zip(("neuradp", "myopic-ilp", "hf-20"), row, strict=True)) if row else {}


def model_path(scenario: str) -> Path:
    """Where the scenario's NeurADP model lives (``models/neuradp-<scenario>.pt``)."""
    return MODELS_DIR / f"neuradp-{scenario}.pt"


# ---------------------------------------------------------------------- configuration
@dataclass
class PaperConfig:
    days: int = 50
    scenarios: list[str] = field(default_factory=lambda: list(PAPER_SCENARIOS))
    policies: list[str] = field(default_factory=lambda: list(PAPER_POLICIES))
    seed: int = 0
    jobs: int = 1
    db: str | None = None
    out: Path = REPO_ROOT / "docs" / "results.md"
    figures: Path | None = REPO_ROOT / "docs" / "figures"
    time_limit_s: float = 1.0
    bound: bool = True
    #: the bound only on test days 0 .. bound_days-1 (None: every day); it costs several seconds a day
    bound_days: int | None = None
    models_dir: Path = MODELS_DIR
    #: floor rules (app/domain/semantics.py): "project" (default) or "authors"
    semantics: str = "project"

    @property
    def n_bound(self) -> int:
        """How many test days (0, 1, ...) get the upper bound."""
        return self.days if self.bound_days is None else min(self.days, self.bound_days)

    def scenario(self, name: str) -> Scenario:
        """The preset ``name`` under this run's semantics."""
        return scenario_of(name, self.semantics)

    def model(self, scenario: str) -> Path | None:
        """The scenario's model: the one trained under this run's semantics (``neuradp-<scenario>-<semantics>.pt``)
        when there is one, else the project-semantics model ``neuradp-<scenario>.pt`` (played as it is)."""
        from app.policies.neuradp.model import scenario_model_name

        for name in dict.fromkeys([scenario_model_name(scenario, self.semantics), scenario_model_name(scenario)]):
            p = self.models_dir / name
            if p.exists():
                return p
        return None


def scenario_of(name: str, semantics: str = "project") -> Scenario:
    """A paper scenario (a preset) played under ``semantics``."""
    sc = PRESETS[name]
    return sc if semantics == "project" else sc.replace(semantics=semantics)


def parse_list(spec: str, allowed: Sequence[str], what: str, extra: Sequence[str] = ()) -> list[str]:
    """A comma list of names from ``allowed`` ('all' for every one) or ``extra`` (by name only); a bad name raises
    PaperError."""
    names = [s.strip() for s in spec.split(",") if s.strip()]
    if not names:
        raise PaperError(f"--{what}: give a comma-separated list or 'all'")
    out: list[str] = []
    for n in names:
        if n == "all":
            out.extend(allowed)
        elif n in allowed or n in extra:
            out.append(n)
        else:
            raise PaperError(f"--{what}: unknown name {n!r}; use {', '.join((*allowed, *extra))} or 'all'")
    return list(dict.fromkeys(out))
