"""``sim_client paper``: every results table and figure of the paper, from one command.

For each scenario (the baseline and the ten sensitivity rows of the paper) and policy
(NeurADP, Myopic-ILP, HF-20/40/60, RF-20/40/60) it replays test days ``0 .. days-1``
(seed 0 by default: the days ``sim_client replay`` uses) and computes the day's upper
bound (:mod:`sim_client.bound`). Every finished day is stored in the results database as
it finishes, in runs tagged with a *paper key* (scenario parameters, policy, seed, ILP time
limit, NeurADP model version, bound version). A later call with the same key, cut off or
asking for more days, simulates only the days the database does not hold yet, so a run
interrupted with Ctrl-C goes on where it stopped. The code version is recorded per run, not
part of the key (the command's own output changes the working tree).

It then writes the tables, with the paper's figures beside them, into the marked section
``<!-- paper:begin -->`` … ``<!-- paper:end -->`` of ``--out`` (the rest of the file is left
as it is) and draws PNG figures under ``--figures`` with matplotlib (Agg backend).

NeurADP needs a model trained for the scenario: ``models/neuradp-<scenario>.pt``. Without
one the scenario's NeurADP cells read "no model".
"""

from __future__ import annotations

import json
import math
import multiprocessing
import statistics
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console

from app.domain.model import Worker, WorkerKind
from app.domain.params import PRESETS, Scenario
from app.domain.semantics import SEMANTICS
from app.policies.base import Policy
from app.policies.registry import BENCHMARK_POLICIES, make_policy
from sim_client.progress import day_progress, default_sigterm, sigterm_interrupts

REPO_ROOT = Path(__file__).resolve().parents[1]
MODELS_DIR = REPO_ROOT / "models"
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

err = Console(stderr=True)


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


def portable_command(args: Sequence[str]) -> str:
    """The ``sim_client paper`` command line as the docs show it: an absolute path (or ``sqlite:///`` URL) inside the
    repository becomes relative to it, one outside it its file name alone (a reader's machine has neither)."""

    def portable(arg: str) -> str:
        prefix, _, path = arg.partition(":///") if arg.startswith("sqlite:///") else ("", "", arg)
        if not path.startswith("/"):
            return arg
        p = Path(path)
        shown = str(p.relative_to(REPO_ROOT)) if p.is_relative_to(REPO_ROOT) else p.name
        return f"{prefix}:///{shown}" if prefix else shown

    return " ".join(["sim_client paper", *(portable(a) for a in args)])


def parse_list(spec: str, allowed: Sequence[str], what: str, extra: Sequence[str] = ()) -> list[str]:
    """A comma list of names from ``allowed`` ('all' for every one) or ``extra`` (by name only); a bad name raises PaperError."""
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


# ---------------------------------------------------------------------- tasks
@dataclass(frozen=True)
class Task:
    scenario: str
    policy: str  # a policy name or BOUND
    day: int


_SOURCES: dict[tuple[str, int], Any] = {}
_POLICIES: dict[tuple[str, str, str | None, float], Policy] = {}


def _source(sc: Scenario, seed: int, days: int) -> Any:
    from sim_client.replay import DaySource, ReplaySpec

    key = (repr(sc), seed)
    if key not in _SOURCES or _SOURCES[key].spec.days < days:
        _SOURCES[key] = DaySource(ReplaySpec(scenario=sc, policies=[], days=days, seed=seed))
    return _SOURCES[key]


def _policy(name: str, sc: Scenario, model: Path | None, time_limit_s: float) -> Policy:
    key = (repr(sc), name, str(model) if model else None, time_limit_s)
    if key not in _POLICIES:
        if name == "neuradp":
            # a model is trained under the project's rules; played under other semantics it is
            # evaluated as it is (as benchmarks/paper_table.py does), not refused
            _POLICIES[key] = make_policy(
                name,
                model_path=model,
                scenario=sc,
                time_limit_s=time_limit_s,
                allow_mismatch=sc.semantics.name != "project",
            )
        elif name == "myopic-ilp":
            _POLICIES[key] = make_policy(name, time_limit_s=time_limit_s)
        else:
            _POLICIES[key] = make_policy(name)
    return _POLICIES[key]


def _series_recorder() -> tuple[dict[str, list], Callable[[int, int, int, Sequence[Worker]], None]]:
    series: dict[str, list] = {"seen": [], "filled": [], "agv_battery": []}

    def record(_e: int, seen: int, filled: int, workers: Sequence[Worker]) -> None:
        series["seen"].append(seen)
        series["filled"].append(filled)
        agv = [w.battery for w in workers if w.kind is WorkerKind.AGV]
        series["agv_battery"].append(round(statistics.fmean(agv), 3) if agv else None)

    return series, record


def run_task(
    task: Task, seed: int, days: int, time_limit_s: float, model: str | None, semantics: str = "project"
) -> dict[str, Any]:
    """Simulate (or bound) one scenario-day; the dict is what the results database stores."""
    from sim_client.bound import day_bound
    from sim_client.simulator import simulate_day

    sc = scenario_of(task.scenario, semantics)
    src = _source(sc, seed, days)
    day, epochs, fleet = src.day(task.day)
    if task.policy == BOUND:
        b = day_bound(src.wh, epochs, fleet, day=day)
        return {
            "day": day,
            "seen": b.seen,
            "filled": b.bound,
            "accepted": b.bound,
            "mean_delivery_minutes": None,
            "mean_agv_battery": None,
            "bound_lp": b.lp,
            "unreachable": b.unreachable,
            "bound_columns": b.columns,
            "wall_s": b.solve_s,
        }
    pol = _policy(task.policy, sc, Path(model) if model else None, time_limit_s)
    series, record = _series_recorder()
    res = simulate_day(src.wh, pol, epochs, fleet, day=day, recorder=record)
    return {**res.to_dict(), "series": series}


def _pool_init() -> None:
    default_sigterm()  # the parent handles Ctrl-C and SIGTERM and stops the pool


def _pool_task(args: tuple[Task, int, int, float, str | None, str]) -> tuple[Task, dict[str, Any]]:
    return args[0], run_task(*args)


def run_tasks(tasks: Sequence[Task], cfg: PaperConfig) -> Iterator[tuple[Task, dict[str, Any]]]:
    """Yield each task's result as it finishes (any order with ``jobs > 1``)."""

    def args(t: Task) -> tuple[Task, int, int, float, str | None, str]:
        m = cfg.model(t.scenario) if t.policy == "neuradp" else None
        return (t, cfg.seed, cfg.days, cfg.time_limit_s, str(m) if m else None, cfg.semantics)

    if cfg.jobs <= 1 or len(tasks) <= 1:
        for t in tasks:
            yield t, run_task(*args(t))
        return
    pool = multiprocessing.Pool(processes=cfg.jobs, initializer=_pool_init)
    try:
        yield from pool.imap_unordered(_pool_task, [args(t) for t in tasks], chunksize=1)
    except BaseException:
        pool.terminate()
        raise
    else:
        pool.close()
    finally:
        pool.join()


# ---------------------------------------------------------------------- the database
def paper_key(cfg: PaperConfig, scenario: str, policy: str, model_version: str | None) -> dict[str, Any]:
    """What identifies a run's days as reusable: same inputs, same policy, same model."""
    key: dict[str, Any] = {"scenario": cfg.scenario(scenario).to_dict(), "policy": policy, "seed": cfg.seed}
    if policy == BOUND:
        key["bound"] = BOUND_VERSION
    else:
        key["time_limit_s"] = cfg.time_limit_s if policy in ("myopic-ilp", "neuradp") else None
        key["model"] = model_version
    return key


def stored_days(store: Any, scenario: str, policy: str, key: dict[str, Any]) -> dict[int, dict[str, Any]]:
    """Day -> stored metrics of every run with this paper key (the first result of a day wins)."""
    from sqlalchemy import select

    from app.db.models import Run

    with store._sessions() as session:  # the store has no query by params; read ids, then get_run
        rows = session.execute(
            select(Run.id, Run.params).where(Run.kind == "replay", Run.policy == policy, Run.scenario_name == scenario)
        ).all()
    out: dict[int, dict[str, Any]] = {}
    for run_id, params in sorted(rows):
        if (params or {}).get("paper_key") != key:
            continue
        run = store.get_run(run_id)
        for d in run["day_results"] if run else []:
            out.setdefault(int(d["day"]), d["metrics"])
    return out


def _model_version(path: Path | None) -> str | None:
    if path is None:
        return None
    meta = path.with_suffix(".json")
    try:
        m = json.loads(meta.read_text())
    except (OSError, ValueError):
        return path.stem
    name, cv = m.get("name"), m.get("code_version")
    return f"{name}@{cv}" if name and cv else (name or path.stem)


# ---------------------------------------------------------------------- the run
@dataclass
class PaperResult:
    cfg: PaperConfig
    #: (scenario, policy or BOUND) -> day -> metrics; policies without a model are absent
    days: dict[tuple[str, str], dict[int, dict[str, Any]]]
    no_model: set[str]
    simulated: list[Task]
    status: str
    wall_s: float


def run_paper(
    cfg: PaperConfig,
    *,
    on_result: Callable[[Task, dict[str, Any]], None] | None = None,
    progress: bool = True,
) -> PaperResult:
    """Fill the database with every missing scenario-day, then return all the days of the tables.

    A KeyboardInterrupt stops the simulation; the finished days are kept and the result
    has ``status == 'interrupted'``.
    """
    from app.db.results import ResultsStore
    from app.settings import database_url_or_default
    from app.version import code_version

    store = ResultsStore(database_url_or_default(cfg.db))
    wanted = range(cfg.days)
    no_model = {s for s in cfg.scenarios if "neuradp" in cfg.policies and cfg.model(s) is None}
    days: dict[tuple[str, str], dict[int, dict[str, Any]]] = {}
    keys: dict[tuple[str, str], dict[str, Any]] = {}
    tasks: list[Task] = []
    for s in cfg.scenarios:
        for p in [*cfg.policies, *([BOUND] if cfg.bound else [])]:
            if p == "neuradp" and s in no_model:
                continue
            key = paper_key(cfg, s, p, _model_version(cfg.model(s)) if p == "neuradp" else None)
            keys[(s, p)] = key
            want = range(cfg.n_bound) if p == BOUND else wanted
            have = {d: m for d, m in stored_days(store, s, p, key).items() if d in want}
            days[(s, p)] = have
            tasks.extend(Task(s, p, d) for d in want if d not in have)
    # the bound first (cheap), then the heuristics, the ILP policies last: short tasks finish early
    weight = {BOUND: 0, "myopic-ilp": 2, "neuradp": 3}
    tasks.sort(key=lambda t: (weight.get(t.policy, 1), t.scenario, t.policy, t.day))
    run_ids: dict[tuple[str, str], int] = {}
    for s, p in dict.fromkeys((t.scenario, t.policy) for t in tasks):
        missing = sorted(t.day for t in tasks if (t.scenario, t.policy) == (s, p))
        run_ids[(s, p)] = store.start_run(
            kind="replay",
            policy=p,
            scenario_name=s,
            scenario=cfg.scenario(s).to_dict(),
            seed=cfg.seed,
            days=missing,
            model_version=keys[(s, p)].get("model"),
            code_version=code_version(),
            orders_source=None,
            fleet_source=None,
            params={"paper_key": keys[(s, p)], "jobs": cfg.jobs, "command": "paper"},
        )
    simulated: list[Task] = []
    status = "finished"
    t0 = time.perf_counter()
    bar = day_progress(err, disable=not progress)
    try:
        with sigterm_interrupts(), bar:
            task_id = bar.add_task("paper", total=len(tasks), info="")
            for t, res in run_tasks(tasks, cfg):
                store.add_day(run_ids[(t.scenario, t.policy)], res)
                days[(t.scenario, t.policy)][t.day] = res
                simulated.append(t)
                if on_result is not None:
                    on_result(t, res)
                bar.update(task_id, advance=1, info=f"{t.scenario} {t.policy} day {t.day}: {res['filled']}/{res['seen']}")
    except KeyboardInterrupt:
        status = "interrupted"
    except BaseException:
        status = "failed"
        raise
    finally:
        for rid in run_ids.values():
            store.finish_run(rid, status)
    return PaperResult(cfg, days, no_model, simulated, status, time.perf_counter() - t0)


# ---------------------------------------------------------------------- tables
@dataclass
class Cell:
    days: int
    seen: float
    filled: float
    sd: float
    delivery: float | None
    battery: float | None


def cell(days: dict[int, dict[str, Any]], n: int) -> Cell | None:
    """Summary of the first ``n`` test days, or None unless all of them are there."""
    rows = [days[d] for d in range(n) if d in days]
    if len(rows) < n or not rows:
        return None
    filled = [float(r["filled"]) for r in rows]
    dl = [r["mean_delivery_minutes"] for r in rows if r.get("mean_delivery_minutes") is not None]
    bt = [r["mean_agv_battery"] for r in rows if r.get("mean_agv_battery") is not None]
    return Cell(
        days=len(rows),
        seen=statistics.fmean(float(r["seen"]) for r in rows),
        filled=statistics.fmean(filled),
        sd=statistics.stdev(filled) if len(filled) > 1 else 0.0,
        delivery=statistics.fmean(dl) if dl else None,
        battery=statistics.fmean(bt) if bt else None,
    )


def _f(x: float | None, fmt: str = ",.2f") -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, fmt)


def _pct(a: float, b: float, seen: float) -> str:
    return f"{100.0 * (a - b) / seen:+.2f}"


def scenario_table(res: PaperResult, s: str) -> list[str]:
    """The paper-style table of one scenario, every policy, with the published figures beside."""
    n = res.cfg.days
    paper = paper_figures(s)
    cells = {p: cell(res.days.get((s, p), {}), n) for p in res.cfg.policies}
    nb = res.cfg.n_bound
    bound = cell(res.days.get((s, BOUND), {}), nb) if res.cfg.bound else None
    ref = cells.get("myopic-ilp")
    sc = PRESETS[s]
    lines = [
        f"### {s}: {sc.description}",
        "",
        "| policy | filled (mean ± sd) | paper | % incr. vs Myopic-ILP | paper | delivery min | paper | AGV battery % | paper | gap to bound % |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for p in res.cfg.policies:
        c = cells[p]
        pf = paper.get(p)
        pm = paper.get("myopic-ilp")
        paper_inc = _pct(pf, pm, PAPER_SEEN) if pf is not None and pm is not None and p != "myopic-ilp" else "-"
        if p == "neuradp" and s in res.no_model:
            lines.append(
                f"| {p} | no model | {_f(pf)} | no model | {paper_inc} | no model | "
                f"{_f(PAPER_DELIVERY.get(p) if s == 'baseline' else None)} | no model | - | no model |"
            )
            continue
        if c is None:
            lines.append(f"| {p} | not run | {_f(pf)} | - | {paper_inc} | - | - | - | - | - |")
            continue
        inc = "-" if ref is None or p == "myopic-ilp" else _pct(c.filled, ref.filled, (c.seen + ref.seen) / 2)
        cb = cell(res.days.get((s, p), {}), nb)  # the policy on the bound's days
        gap = "-" if bound is None or cb is None or bound.filled <= 0 else f"{100.0 * (bound.filled - cb.filled) / bound.filled:.2f}"
        lines.append(
            f"| {p} | {c.filled:,.2f} ± {c.sd:.2f} | {_f(pf)} | {inc} | {paper_inc} | {_f(c.delivery)} | "
            f"{_f(PAPER_DELIVERY.get(p) if s == 'baseline' else None)} | {_f(c.battery if sc.agvs else None)} | "
            f"{_f(PAPER_BATTERY.get(p) if s == 'baseline' else None)} | {gap} |"
        )
    seen = next((c.seen for c in [*cells.values(), bound] if c is not None), None)
    lines.append("")
    lines.append(
        f"Orders seen: {_f(seen)} a day (paper: {PAPER_SEEN:,.2f}). Upper bound: "
        + (f"{bound.filled:,.2f} ± {bound.sd:.2f} orders a day{_bound_days_note(res.cfg)}." if bound else "not computed.")
    )
    return lines


def _bound_days_note(cfg: PaperConfig) -> str:
    """`` on test days 0–K`` when the bound covers fewer days than the policies, else nothing."""
    return f" on test days 0–{cfg.n_bound - 1}" if cfg.n_bound < cfg.days else ""


def summary_table(res: PaperResult) -> list[str]:
    """One row per scenario: NeurADP, Myopic-ILP and HF-20 beside the paper, the bound."""
    n = res.cfg.days
    lines = [
        f"| scenario | seen | upper bound{_bound_days_note(res.cfg)} | NeurADP | paper | Myopic-ILP | paper | HF-20 | paper | NeurADP − Myopic-ILP, % of seen | paper |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for s in res.cfg.scenarios:
        paper = paper_figures(s)
        c = {p: cell(res.days.get((s, p), {}), n) for p in ("neuradp", "myopic-ilp", "hf-20")}
        b = cell(res.days.get((s, BOUND), {}), res.cfg.n_bound)
        seen = next((x.seen for x in [*c.values(), b] if x is not None), None)

        def show(p: str, cells: dict[str, Cell | None] = c, scen: str = s) -> str:
            if p == "neuradp" and scen in res.no_model:
                return "no model"
            x = cells[p]
            return "-" if x is None else f"{x.filled:,.2f}"

        nm, mm = c["neuradp"], c["myopic-ilp"]
        ours = _pct(nm.filled, mm.filled, (nm.seen + mm.seen) / 2) if nm and mm and s not in res.no_model else "-"
        if s in res.no_model:
            ours = "no model"
        pn, pm = paper.get("neuradp"), paper.get("myopic-ilp")
        theirs = _pct(pn, pm, PAPER_SEEN) if pn is not None and pm is not None else "-"
        lines.append(
            f"| {s} | {_f(seen)} | {_f(b.filled if b else None)} | {show('neuradp')} | {_f(pn)} | "
            f"{show('myopic-ilp')} | {_f(pm)} | {show('hf-20')} | {_f(paper.get('hf-20'))} | {ours} | {theirs} |"
        )
    return lines


def cost_table(res: PaperResult) -> list[str]:
    """Seconds per scenario-day (the stored ``wall_s`` of each day, one process), to size a longer run."""
    n = res.cfg.days
    names = [*res.cfg.policies, *([BOUND] if res.cfg.bound else [])]
    lines = [
        "### Cost per scenario-day",
        "",
        "Wall seconds of one simulated day (or one day's bound), as each day recorded it in its own process; "
        "the sum over policies is one scenario-day of this command with `--jobs 1`.",
        "",
        "| policy | days | mean s | max s |",
        "|---|---|---|---|",
    ]
    total = 0.0
    for p in names:
        walls = [
            float(d[i]["wall_s"])
            for (s, q), d in res.days.items()
            if q == p
            for i in range(n)
            if i in d and d[i].get("wall_s") is not None
        ]
        if walls:
            total += statistics.fmean(walls)
            lines.append(f"| {p} | {len(walls)} | {statistics.fmean(walls):.2f} | {max(walls):.2f} |")
    lines += ["", f"One scenario-day, every policy above: about {total:.0f} s."]
    return lines


def render(res: PaperResult, figures: Sequence[Path], command: str, code: str | None = None) -> str:
    """The Markdown of the marked section (``code``: the code version, default: now)."""
    cfg = res.cfg
    from app.version import code_version

    code = code or code_version()

    lines = [
        BEGIN,
        "## The paper's tables (written by `sim_client paper`)",
        "",
        f"Generated by `{command}` (code {code}): test days 0–{cfg.days - 1} ({cfg.days} a scenario), "
        f"order seed {cfg.seed}, generated fleets, `{cfg.semantics}` semantics, ILP time limit {cfg.time_limit_s:g} s, policies called in-process. "
        "Orders filled = delivered by their deadline. \"% incr. vs Myopic-ILP\" = (policy − Myopic-ILP) / orders seen × 100, "
        f"the paper's definition (its figures use its {PAPER_SEEN:,.2f} orders seen). \"Gap to bound\" = "
        "(upper bound − filled) / upper bound × 100, with the upper bound of `sim_client/bound.py` (an LP relaxation of "
        "each day with every arrival known, whose columns are workers' trips rounded up to whole epochs: no policy can fill more; "
        "see that module for why it is valid and what it leaves out)"
        + (
            f"; the bound was computed on test days 0–{cfg.n_bound - 1} only (`--bound-days {cfg.n_bound}`), and every gap "
            "to it and every \"upper bound\" cell is over those days. "
            if cfg.bound and cfg.n_bound < cfg.days
            else ". "
        )
        + "NeurADP runs only where `models/neuradp-<scenario>.pt` exists; elsewhere its cells say \"no model\". "
        "The paper publishes delivery time and AGV battery for the baseline only.",
        "",
        "### Summary: every scenario",
        "",
        *summary_table(res),
        "",
    ]
    for s in cfg.scenarios:
        lines += [*scenario_table(res, s), ""]
    lines += [*cost_table(res), ""]
    if figures:
        lines += ["### Figures", ""]
        for f in figures:
            rel = _relative(f, cfg.out.parent)
            lines.append(f"![{f.stem}]({rel})")
            lines.append("")
    lines.append(END)
    return "\n".join(lines) + "\n"


def _relative(path: Path, base: Path) -> str:
    try:
        return str(path.resolve().relative_to(base.resolve()))
    except ValueError:
        import os

        return os.path.relpath(path.resolve(), base.resolve())


def write_section(out: Path, section: str) -> None:
    """Replace the marked section of ``out`` (append it when the file has none; create the file)."""
    text = out.read_text() if out.exists() else ""
    if BEGIN in text and END in text and text.index(BEGIN) < text.index(END):
        head, rest = text.split(BEGIN, 1)
        tail = rest.split(END, 1)[1]
        text = head + section.rstrip("\n") + tail
    else:
        text = (text.rstrip("\n") + "\n\n" if text else "") + section
    out.write_text(text)


# ---------------------------------------------------------------------- figures
def draw_figures(res: PaperResult, out_dir: Path) -> list[Path]:
    """Draw the PNG figures; return their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    cfg = res.cfg
    n = cfg.days
    made: list[Path] = []

    # 1. orders filled per scenario and policy, the paper's figures as markers, the bound as a line
    fig, ax = plt.subplots(figsize=(15, 5.5))
    pols = list(cfg.policies)
    width = 0.8 / max(1, len(pols))
    colors = plt.get_cmap("tab10")
    for j, p in enumerate(pols):
        xs, ys, es, px, py = [], [], [], [], []
        for i, s in enumerate(cfg.scenarios):
            c = cell(res.days.get((s, p), {}), n)
            x = i - 0.4 + width * (j + 0.5)
            if c is not None and not (p == "neuradp" and s in res.no_model):
                xs.append(x)
                ys.append(c.filled)
                es.append(c.sd)
            pf = paper_figures(s).get(p)
            if pf is not None:
                px.append(x)
                py.append(pf)
        ax.bar(xs, ys, width, yerr=es, label=p, color=colors(j % 10), capsize=2)
        ax.scatter(px, py, marker="_", s=120, color="black", zorder=3, label="paper" if j == 0 else None)
    for i, s in enumerate(cfg.scenarios):
        b = cell(res.days.get((s, BOUND), {}), cfg.n_bound)
        if b is not None:
            label = "upper bound" + _bound_days_note(cfg)
            ax.hlines(b.filled, i - 0.42, i + 0.42, colors="grey", linestyles="dashed", label=label if i == 0 else "_nolegend_")
    ax.set_xticks(range(len(cfg.scenarios)), cfg.scenarios, rotation=25, ha="right")
    ax.set_ylabel(f"orders filled per day (mean of {n} test day(s))")
    lows = [c.filled for (s, p), d in res.days.items() if p != BOUND and (c := cell(d, n)) is not None]
    if lows:
        ax.set_ylim(min(lows) * 0.9, None)
    ax.set_title("Orders filled per scenario and policy (bars: ours ± sd; black ticks: the paper; dashed: upper bound)")
    ax.legend(fontsize=8, loc="center left", bbox_to_anchor=(1.0, 0.5))
    fig.tight_layout()
    made.append(_save(fig, out_dir / "orders_filled.png"))

    # 2. orders seen and filled per hour, and the AGVs' mean battery, over the day (mean over the test days)
    s0 = next((s for s in cfg.scenarios if any(_series(res, s, p, n) for p in pols)), None)
    if s0 is not None:
        fig, (a1, a2) = plt.subplots(2, 1, figsize=(11, 7), sharex=True)
        per_hour = 60.0 / PRESETS[s0].epoch_minutes
        seen_drawn = False
        for j, p in enumerate(pols):
            ser = _series(res, s0, p, n)
            if not ser:
                continue
            seen = [statistics.fmean(x) for x in zip(*(d["seen"] for d in ser), strict=False)]
            filled = [statistics.fmean(x) for x in zip(*(d["filled"] for d in ser), strict=False)]
            hours = [(e + 0.5) / per_hour for e in range(len(seen))]
            win = max(1, round(per_hour))  # a one-hour moving sum, centred
            half = win // 2

            def hourly(xs: list[float], w: int = win, hw: int = half) -> list[float]:
                return [sum(xs[max(0, e - hw) : e - hw + w]) * w / len(xs[max(0, e - hw) : e - hw + w]) for e in range(len(xs))]

            if not seen_drawn:
                a1.plot(hours, hourly(seen), color="black", lw=1.5, label="orders seen")
                seen_drawn = True
            a1.plot(hours, hourly(filled), label=p, color=colors(j % 10), lw=1.2)
            bat = [
                statistics.fmean(v for v in x if v is not None) if any(v is not None for v in x) else math.nan
                for x in zip(*(d["agv_battery"] for d in ser), strict=False)
            ]
            if any(not math.isnan(b) for b in bat):
                a2.plot(hours, bat, label=p, color=colors(j % 10), lw=1.2)
        a1.set_ylabel("orders per hour")
        a1.set_title(f"{s0}: orders seen and filled (delivered) per hour, AGV battery (mean of {n} test day(s))")
        a1.legend(ncol=5, fontsize=8)
        a2.set_ylabel("mean AGV battery (%)")
        a2.set_xlabel("hour of the day")
        a2.set_xlim(0, 24)
        fig.tight_layout()
        made.append(_save(fig, out_dir / "day_profile.png"))

    # 3. training curves from the models' metadata
    metas = []
    for s in cfg.scenarios:
        meta_path = cfg.models_dir / f"neuradp-{s}.json"
        try:
            m = json.loads(meta_path.read_text())
        except (OSError, ValueError):
            continue
        if m.get("eval_history"):
            metas.append((s, m))
    if metas:
        fig, ax = plt.subplots(figsize=(10, 5))
        palette = plt.get_cmap("tab20")
        for j, (s, m) in enumerate(metas):
            hist = m["eval_history"]
            pts = [_points_over_myopic(h, m) for h in hist]
            xs = [h["training_day"] for h, p in zip(hist, pts, strict=True) if p is not None]
            ys = [p for p in pts if p is not None]
            if not xs:
                continue
            color = palette(j % 20)
            ax.plot(xs, ys, marker="o", ms=4, color=color, label=s)
            best = m.get("best_eval_training_day")
            if best in xs:
                ax.plot([best], [ys[xs.index(best)]], marker="o", ms=11, mfc="none", mec=color, mew=1.5)
        ax.axhline(0.0, color="black", lw=0.8)
        ax.set_xlabel("training days")
        ax.set_ylabel("points of orders seen over Myopic-ILP")
        ax.set_title("NeurADP training: each model's held-out evaluations against Myopic-ILP on the same days (circled: the weights kept)")
        ax.title.set_fontsize(10)
        ax.legend(fontsize=8, loc="center left", bbox_to_anchor=(1.01, 0.5))
        fig.tight_layout()
        made.append(_save(fig, out_dir / "training_curve.png"))
    return made


def _points_over_myopic(h: dict[str, Any], meta: dict[str, Any]) -> float | None:
    """One evaluation's points of orders seen over Myopic-ILP on the same days (as the trainer logged it, or from its means)."""
    if h.get("points_over_myopic") is not None:
        return float(h["points_over_myopic"])
    my, seen = h.get("myopic_mean", meta.get("myopic_eval_filled_mean")), meta.get("eval_seen")
    if isinstance(seen, list):
        seen = statistics.fmean(seen) if seen else None
    if my is None or not seen or h.get("eval_filled_mean") is None:
        return None
    return (float(h["eval_filled_mean"]) - float(my)) / float(seen) * 100.0


def _series(res: PaperResult, s: str, p: str, n: int) -> list[dict[str, list]]:
    d = res.days.get((s, p), {})
    return [d[i]["series"] for i in range(n) if i in d and isinstance(d[i].get("series"), dict)]


def _save(fig: Any, path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig.savefig(path, dpi=110, metadata={"Software": None})
    plt.close(fig)
    return path


# ---------------------------------------------------------------------- the command
def paper(
    days: Annotated[int, typer.Option(min=1, help="test days per scenario (days 0..N-1)")] = 50,
    scenarios: Annotated[str, typer.Option(help="comma list of the paper's scenarios, or all; also baseline-disrupted (the real floor, by name only)")] = "all",
    policies: Annotated[str, typer.Option(help="comma list of neuradp, myopic-ilp, hf-20/40/60, rf-20/40/60, or all")] = "all",
    jobs: Annotated[int, typer.Option(min=1, help="scenario-days simulated in parallel processes")] = 1,
    db: Annotated[str | None, typer.Option(help="results database (SQLAlchemy URL); default var/dispatch.db")] = None,
    out: Annotated[Path, typer.Option(help="Markdown file whose marked section gets the tables")] = Path("docs/results.md"),
    figures: Annotated[Path, typer.Option(help="folder for the PNG figures")] = Path("docs/figures"),
    seed: Annotated[int, typer.Option(help="order generator seed")] = 0,
    time_limit: Annotated[float, typer.Option(min=0.001, help="decision time limit per epoch, seconds (ILP policies: the search gets what enumeration and scoring leave)")] = 1.0,
    no_bound: Annotated[bool, typer.Option("--no-bound", help="skip the upper bound")] = False,
    bound_days: Annotated[int | None, typer.Option(min=1, help="compute the upper bound on test days 0..K-1 only (default: every day; a day's bound costs several seconds); gaps to it are over those days")] = None,
    semantics: Annotated[str, typer.Option(help="floor rules: project (default) or authors (the authors' simulator)")] = "project",
) -> None:
    """Replay every paper scenario x policy, compute the bound, write the tables and draw the figures (resumable)."""
    from sim_client.cli import fail

    try:
        cfg = PaperConfig(
            days=days,
            scenarios=parse_list(scenarios, PAPER_SCENARIOS, "scenarios", FLOOR_SCENARIOS),
            policies=parse_list(policies, PAPER_POLICIES, "policies"),
            seed=seed,
            jobs=jobs,
            db=db,
            out=out,
            figures=figures,
            time_limit_s=time_limit,
            bound=not no_bound,
            bound_days=bound_days,
            semantics=semantics,
        )
        if semantics not in SEMANTICS:
            raise PaperError(f"--semantics: unknown semantics {semantics!r}; use {', '.join(SEMANTICS)}")
        if out.exists() and not out.is_file():
            raise PaperError(f"--out {out}: not a file")
        if not out.parent.is_dir():
            raise PaperError(f"--out {out}: folder {out.parent} does not exist")
        if figures.exists() and not figures.is_dir():
            raise PaperError(f"--figures {figures}: not a folder")
    except PaperError as exc:
        fail(str(exc))
    try:
        from app.db.results import ResultsStore
        from app.settings import database_url_or_default

        ResultsStore(database_url_or_default(db)).list_runs(limit=1)
    except Exception as exc:  # an unusable --db URL is a user error
        fail(f"results database {db or 'default'}: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}")
    missing = [s for s in cfg.scenarios if "neuradp" in cfg.policies and cfg.model(s) is None]
    if missing:
        err.print(
            f"note: no NeurADP model (models/neuradp-<scenario>.pt) for {', '.join(missing)}: their NeurADP cells read 'no model'",
            soft_wrap=True,
            highlight=False,
        )
    from app.version import code_version

    code = code_version()  # before this command writes its figures and tables into the tree
    try:
        res = run_paper(cfg, progress=True)
    except Exception as exc:  # an unusable --db URL, an unreadable model
        fail(f"{str(exc).splitlines()[0] if str(exc) else type(exc).__name__}")
    if res.status == "interrupted":
        err.print(f"interrupted: {len(res.simulated)} day(s) finished and kept; run the same command again to go on")
        raise typer.Exit(130)
    made = draw_figures(res, cfg.figures) if cfg.figures is not None else []
    command = portable_command(sys.argv[2:])
    write_section(cfg.out, render(res, made, command, code))
    n_sim = len(res.simulated)
    err.print(
        f"{n_sim} scenario-day(s) simulated in {res.wall_s:.0f} s"
        + (f" ({res.wall_s / n_sim:.2f} s each with {cfg.jobs} job(s))" if n_sim else " (all were in the database)")
        + f"; tables written to {cfg.out}, {len(made)} figure(s) to {cfg.figures}"
    )
