"""The per-worker value network and its checkpoint format.

Architecture ``ARCH_VERSION`` ("mlp-emb-v1"): each path slot's node (position, then the
pending pick-ups in visiting order) goes through a learned node embedding (``emb_dim``);
the slot embeddings are concatenated with the normalised scalar features (deadline slack
per slot, time of day, load, kind, battery, fleet context; see :mod:`.features`; with
``input_norm`` also standardised by a per-feature mean and sd from the training days) and read
by two dense ELU layers (``hidden``) and one linear output, times ``value_scale``.

Departure from the authors' network (100-d embeddings, LSTM 200, dense 300+300, ~435k
parameters): the path here has at most ``1 + capacity`` slots (3 at the baseline), so a
concatenation of slot embeddings carries the same information as an LSTM over it with
no recurrence. The trainer's default sizes are 32-d embeddings and 256-unit layers (~100k
parameters with the pds-v2 features; one batched forward pass over ~800 candidate actions
≈ 2 ms on one loaded CPU core); ``ModelConfig``'s own defaults (16, 128: ~30k, the shipped
models before them, < 1 ms) are what a network built without sizes gets. Every input
is normalised (see :mod:`.features`) and the output is scaled by ``value_scale`` so the
network regresses values of order 1.

A checkpoint (``.pt``) holds the weights and the :class:`ModelConfig`; beside it a
``.json`` holds the metadata (scenario, versions, training days, seeds, eval figures,
code version). :func:`load_model` refuses a model whose scenario or feature version
does not match the warehouse unless ``allow_mismatch=True``; the fleet size may differ from the
training fleet's by up to :data:`FLEET_RANGE` workers of each kind (:func:`fleet_fit`).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch
from torch import nn

from app.domain.params import Scenario
from app.domain.semantics import Semantics
from app.domain.warehouse import Warehouse
from app.policies.neuradp.features import (
    FEATURE_VERSION,
    FEATURE_VERSIONS,
    check_features,
    max_capacity,
    n_float,
    uses_demand,
)
from app.settings import shipped_models_dir

ARCH_VERSION = "mlp-emb-v1"
DEFAULT_MODEL = shipped_models_dir() / "neuradp-baseline.pt"


def scenario_model_name(scenario_name: str, semantics: str = "project") -> str:
    """The file name of a scenario's own model: ``neuradp-<scenario>.pt``, with ``-<semantics>``
    before the suffix for a floor played under other semantics than the project's."""
    return f"neuradp-{scenario_name}.pt" if semantics == "project" else f"neuradp-{scenario_name}-{semantics}.pt"


def default_model_for(scenario_name: str | None, semantics: str = "project", folder: str | Path | None = None) -> Path:
    """The model a scenario gets when none is named: its own model in ``folder`` (default: the
    shipped ``models/``) when that file exists (``sim_client train --scenario X`` writes
    ``models/neuradp-X.pt``), else the folder's baseline model."""
    base = Path(folder) if folder is not None else DEFAULT_MODEL.parent
    if scenario_name:
        own = base / scenario_model_name(scenario_name, semantics)
        if own.exists():
            return own
    return base / DEFAULT_MODEL.name


@dataclass(frozen=True)
class ModelConfig:
    """Shape of the value network (fixed by the warehouse, plus sizes)."""

    n_nodes: int
    slots: int
    n_float: int
    emb_dim: int = 16
    hidden: int = 128
    value_scale: float = 100.0
    #: the feature version the network reads (:mod:`.features`); checkpoints without it are pds-v1
    features: str = FEATURE_VERSION
    #: epochs of the day of the demand map the network carries (pds-v3; 0: none)
    demand_epochs: int = 0
    #: standardise the float inputs with a per-feature mean and sd carried by the network (set from the
    #: training days' rows, :meth:`ValueNet.set_input_norm`); False: the scenario-constant scaling alone
    input_norm: bool = False

    @classmethod
    def for_warehouse(cls, wh: Warehouse, **kw: Any) -> ModelConfig:
        features = check_features(kw.pop("features", FEATURE_VERSION))
        return cls(
            n_nodes=wh.layout.n,
            slots=1 + max_capacity(wh),
            n_float=n_float(wh, features),
            features=features,
            demand_epochs=wh.scenario.epochs if uses_demand(features) else 0,
            **kw,
        )


class ValueNet(nn.Module):
    """V(post-decision state of one worker, fleet context)."""

    #: buffers of a network built with ``input_norm`` (absent otherwise)
    float_mean: torch.Tensor
    float_std: torch.Tensor

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.emb = nn.Embedding(cfg.n_nodes + 1, cfg.emb_dim)  # last index = padding
        d_in = cfg.slots * cfg.emb_dim + cfg.n_float
        self.mlp = nn.Sequential(
            nn.Linear(d_in, cfg.hidden),
            nn.ELU(),
            nn.Linear(cfg.hidden, cfg.hidden),
            nn.ELU(),
            nn.Linear(cfg.hidden, 1),
        )
        head = self.mlp[-1]
        assert isinstance(head, nn.Linear)
        nn.init.zeros_(head.weight)
        nn.init.zeros_(head.bias)
        if cfg.demand_epochs:
            #: the demand map (pds-v3): mean orders arriving per epoch of the day and node, from the training days
            self.register_buffer("demand", torch.zeros(cfg.demand_epochs, cfg.n_nodes))
        if cfg.input_norm:
            #: the float inputs' mean and sd (identity until set: mean 0, sd 1)
            self.register_buffer("float_mean", torch.zeros(cfg.n_float))
            self.register_buffer("float_std", torch.ones(cfg.n_float))

    def demand_map(self) -> Any:
        """The demand map the features read (numpy float32, (epochs, nodes)), or None for a network without one."""
        d = getattr(self, "demand", None)
        return None if d is None else d.numpy()

    def set_demand_map(self, demand: Any) -> None:
        """Store a demand map (:func:`app.policies.neuradp.features.demand_map`) in the network."""
        buf = getattr(self, "demand", None)
        if not isinstance(buf, torch.Tensor):
            raise ValueError(f"this network reads {self.cfg.features} features: it carries no demand map")
        with torch.no_grad():
            buf.copy_(torch.as_tensor(demand, dtype=torch.float32))

    def set_input_norm(self, floats: Any, min_std: float = 1e-3) -> None:
        """Set the input standardisation from feature rows ``floats`` ((rows, n_float)): each feature's
        mean and sd over the rows; a feature whose sd is below ``min_std`` (constant over the rows, a
        one-hot bucket never seen) keeps sd 1, so it is only shifted."""
        if not self.cfg.input_norm:
            raise ValueError("this network was built without input_norm: it carries no input standardisation")
        x = torch.as_tensor(floats, dtype=torch.float64)
        if x.ndim != 2 or x.shape[1] != self.cfg.n_float or x.shape[0] < 2:
            raise ValueError(
                f"input standardisation needs at least 2 rows of {self.cfg.n_float} floats, got shape {tuple(x.shape)}"
            )
        sd = x.std(dim=0)
        with torch.no_grad():
            self.float_mean.copy_(x.mean(dim=0).float())
            self.float_std.copy_(torch.where(sd < min_std, torch.ones_like(sd), sd).float())

    def input_norm(self) -> tuple[Any, Any] | None:
        """The (mean, sd) the float inputs are standardised with (numpy float32), or None without input_norm."""
        return (self.float_mean.numpy().copy(), self.float_std.numpy().copy()) if self.cfg.input_norm else None

    def forward(self, nodes: torch.Tensor, floats: torch.Tensor) -> torch.Tensor:
        if self.cfg.input_norm:
            floats = (floats - self.float_mean) / self.float_std
        e = self.emb(nodes).flatten(1)
        return self.mlp(torch.cat([e, floats], dim=1)).squeeze(1) * self.cfg.value_scale


def value_of(net: ValueNet, nodes: Any, floats: Any) -> Any:
    """Values (numpy float64) of feature rows (numpy arrays), without gradients."""
    import numpy as np

    if len(nodes) == 0:
        return np.zeros(0)
    with torch.inference_mode():
        v = net(torch.from_numpy(nodes), torch.from_numpy(floats))
    return v.numpy().astype(np.float64)


#: scenario fields that describe how the floor is played or protected, not what a model learned:
#: a model serves a warehouse whatever their values
FLOOR_ONLY = ("description", "battery_reserve", "disruptions")


def scenario_key(wh: Warehouse) -> dict[str, Any]:
    """The scenario parameters a model is tied to (description excluded)."""
    d = wh.scenario.to_dict()
    for k in FLOOR_ONLY:
        d.pop(k, None)
    return d


def layout_fingerprint(wh: Warehouse) -> str:
    """A hash of the layout's graph (not its name or file path): the same floor sent inline or by file matches."""
    d = wh.layout.to_dict()
    d.pop("name", None)
    return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


def save_model(net: ValueNet, path: str | Path, wh: Warehouse, metadata: dict[str, Any]) -> tuple[Path, Path]:
    """Write ``path`` (.pt: weights + config) and the ``.json`` metadata beside it."""
    p = Path(path)
    p = p if p.suffix == ".pt" else p.with_name(p.name + ".pt")
    p.parent.mkdir(parents=True, exist_ok=True)
    meta = {
        "feature_version": net.cfg.features,
        "arch_version": ARCH_VERSION,
        "scenario": scenario_key(wh),
        "layout_fingerprint": layout_fingerprint(wh),
        "config": asdict(net.cfg),
        **metadata,
    }
    try:
        from app.version import code_version  # type: ignore[import-not-found]

        meta.setdefault("code_version", code_version())
    except Exception:  # noqa: BLE001 - the version module is optional
        meta.setdefault("code_version", None)
    torch.save({"config": asdict(net.cfg), "state_dict": net.state_dict(), "meta": meta}, p)
    j = p.with_suffix(".json")
    j.write_text(json.dumps(meta, indent=2, sort_keys=True, default=str) + "\n")
    return p, j


def read_model(path: str | Path | None) -> tuple[ValueNet, dict[str, Any]]:
    """Read a model file (default: the shipped baseline model) without checking it fits a warehouse."""
    p = Path(path) if path is not None else DEFAULT_MODEL
    if p.suffix != ".pt":
        p = p.with_name(p.name + ".pt")  # "models/neuradp-speed-h1-a0.5" is neuradp-speed-h1-a0.5.pt
    if not p.exists():
        raise ValueError(f"NeurADP model {p.resolve()} not found (train one with `sim_client train`)")
    ck = torch.load(p, map_location="cpu", weights_only=False)
    meta: dict[str, Any] = dict(ck.get("meta", {}))
    meta.setdefault("path", str(p))
    net = ValueNet(ModelConfig(**ck["config"]))
    net.load_state_dict(ck["state_dict"])
    net.eval()
    return net, meta


#: How many workers of each kind a warehouse's fleet may have more or fewer than the fleet a model was
#: trained on, and still be served by that model (its value is per worker). Measured with
#: benchmarks/fleet_range.py (the shipped baseline model, trained on 5 humans + 5 AGVs, against Myopic-ILP
#: on test days 0-9 with 3..7 humans and 3..7 AGVs): NeurADP is ahead on every day at every fleet of the span,
#: by +1.82 (7 humans, the smallest; it shrinks as humans are added) to +4.34 points of orders seen. Nothing
#: beyond the span was measured. Figures: docs/results.md, "NeurADP on other fleet sizes".
FLEET_RANGE = 2
#: the scenario fields that count the fleet (matched within FLEET_RANGE, not exactly)
FLEET_FIELDS = {"human": "humans", "agv": "agvs"}


def fleet_fit(meta: dict[str, Any], humans: int, agvs: int) -> dict[str, Any]:
    """How a fleet of ``humans`` + ``agvs`` fits the fleet the model of ``meta`` was trained on.

    Returns ``{"trained": {"human": H, "agv": A}, "warehouse": {"human": h, "agv": a},
    "range": {"human": [lo, hi], "agv": [lo, hi]}, "within_range": bool}``: per kind the model
    serves ``trained - FLEET_RANGE … trained + FLEET_RANGE`` workers, never fewer than one of a
    kind it was trained with and none of a kind it never saw (its range is then ``[0, 0]``).
    A model whose metadata names no fleet counts as trained on the default scenario's.
    """
    sc = meta.get("scenario") or {}
    trained = {k: int(sc[f]) if f in sc else getattr(Scenario(), f) for k, f in FLEET_FIELDS.items()}
    have = {"human": int(humans), "agv": int(agvs)}
    rng = {k: [max(1, n - FLEET_RANGE), n + FLEET_RANGE] if n > 0 else [0, 0] for k, n in trained.items()}
    within = all(rng[k][0] <= have[k] <= rng[k][1] for k in FLEET_FIELDS)
    return {"trained": trained, "warehouse": have, "range": rng, "within_range": within}


def _fleet_words(fleet: dict[str, int]) -> str:
    return f"{fleet['human']} humans + {fleet['agv']} AGVs"


def fleet_problem(fit: dict[str, Any]) -> str | None:
    """The refusal text of a :func:`fleet_fit` result beyond the range (None within it)."""
    if fit["within_range"]:
        return None
    r = fit["range"]
    return (
        f"fleet beyond the model's range (model trained on {_fleet_words(fit['trained'])}, warehouse "
        f"{_fleet_words(fit['warehouse'])}; range: ±{FLEET_RANGE} workers of each kind, humans "
        f"{r['human'][0]}-{r['human'][1]}, AGVs {r['agv'][0]}-{r['agv'][1]}: benchmarks/fleet_range.py)"
    )


def check_model(net: ValueNet, meta: dict[str, Any], wh: Warehouse, *, allow_mismatch: bool = False) -> None:
    """Refuse (ValueError) a model whose scenario, feature or architecture version does not match ``wh``.

    The fleet size is the one part of the scenario matched within a range: ``wh``'s humans and
    AGVs may each differ by up to :data:`FLEET_RANGE` from the model's training fleet
    (:func:`fleet_fit`); beyond it the refusal names both fleets and the range.

    A network whose input shape cannot fit the warehouse (another layout size or capacity)
    is refused even with ``allow_mismatch``.
    """
    where = meta.get("path", "model")
    problems = []
    if meta.get("feature_version") not in FEATURE_VERSIONS or meta.get("feature_version") != net.cfg.features:
        problems.append(
            f"feature version {meta.get('feature_version')!r} is not the network's {net.cfg.features!r} "
            f"(known: {', '.join(FEATURE_VERSIONS)})"
        )
    if meta.get("arch_version") != ARCH_VERSION:
        problems.append(f"architecture {meta.get('arch_version')!r} != {ARCH_VERSION!r}")
    mine = scenario_key(wh)
    # a model whose metadata records no semantics counts as trained for the default ones
    theirs = {"semantics": Semantics().to_dict(), **meta.get("scenario", {})}
    skip = {"name", *FLEET_FIELDS.values()}  # the fleet size: within FLEET_RANGE of the model's (fleet_fit)
    fleet = fleet_problem(fleet_fit(meta, wh.scenario.humans, wh.scenario.agvs))
    if fleet is not None:
        problems.append(fleet)
    fp = meta.get("layout_fingerprint")
    if fp is not None:  # compare the floor itself: a layout file and the same graph sent inline match
        skip.add("layout")
        if fp != layout_fingerprint(wh):
            problems.append(f"layout differs (model {theirs.get('layout')!r}, warehouse {mine.get('layout')!r})")
    diff = sorted(k for k in set(mine) | set(theirs) if k not in skip and mine.get(k) != theirs.get(k))
    if diff:
        problems.append(
            "scenario differs in "
            + ", ".join(f"{k} (model {theirs.get(k)!r}, warehouse {mine.get(k)!r})" for k in diff)
        )
    cfg = net.cfg
    if cfg.features not in FEATURE_VERSIONS:
        raise ValueError(
            f"NeurADP model {where} reads unknown features {cfg.features!r} (known: {', '.join(FEATURE_VERSIONS)})"
        )
    want = ModelConfig.for_warehouse(
        wh,
        emb_dim=cfg.emb_dim,
        hidden=cfg.hidden,
        value_scale=cfg.value_scale,
        features=cfg.features,
        input_norm=cfg.input_norm,
    )
    if cfg != want:
        raise ValueError(f"NeurADP model {where} does not fit this warehouse: network shape {cfg} != {want}")
    if problems and not allow_mismatch:
        raise ValueError(
            f"NeurADP model {where} was trained for another setting: {'; '.join(problems)}. "
            "Train a model for this warehouse (sim_client train --scenario ..., docs/training.md)."
        )


def load_model(
    path: str | Path | None, wh: Warehouse, *, allow_mismatch: bool = False
) -> tuple[ValueNet, dict[str, Any]]:
    """Load a model for ``wh``; refuse (ValueError) a scenario/feature/architecture mismatch."""
    net, meta = read_model(path)
    check_model(net, meta, wh, allow_mismatch=allow_mismatch)
    return net, meta
