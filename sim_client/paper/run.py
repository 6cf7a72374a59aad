"""The paper's run: one task per scenario-day (a policy's day or the day's bound), simulated in a pool, and the
results database as the cache of finished days (a run's *paper key* says which stored days it may reuse)."""

from __future__ import annotations

import json
import multiprocessing
import statistics
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from app.domain.model import Worker, WorkerKind
from app.domain.params import Scenario
from app.policies.base import Policy
from app.settings import database_url_or_default
from sim_client.console import err
from sim_client.paper.config import BOUND, BOUND_VERSION, PaperConfig, scenario_of
from sim_client.progress import day_progress, default_sigterm, sigterm_interrupts


# ---------------------------------------------------------------------- tasks
@dataclass(frozen=True)
class Task:
    scenario: str
    policy: str  # a policy name or BOUND
    day: int


def paper_policy(name: str, sc: Scenario, model: Path | None, time_limit_s: float) -> Policy:
    """The policy ``name`` as the paper plays it in scenario ``sc`` (built once per process, see
    :class:`~sim_client.policies.PolicyContext`)."""
    from sim_client.policies import process_context

    context = process_context()
    if name == "neuradp":
        # a model is trained under the project's rules; played under other semantics it is
        # evaluated as it is (as benchmarks/paper_table.py does), not refused
        return context.policy(
            name,
            scope=sc,
            model_path=model,
            scenario=sc,
            time_limit_s=time_limit_s,
            allow_mismatch=sc.semantics.name != "project",
        )
    if name == "myopic-ilp":
        return context.policy(name, scope=sc, time_limit_s=time_limit_s)
    return context.policy(name, scope=sc)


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
    from sim_client.policies import process_context
    from sim_client.simulator import simulate_day

    sc = scenario_of(task.scenario, semantics)
    src = process_context().scenario_source(sc, seed, days)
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
    pol = paper_policy(task.policy, sc, Path(model) if model else None, time_limit_s)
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

    store = ResultsStore(database_url_or_default(cfg.db))
    plan = plan_tasks(cfg, store)
    run_ids = start_runs(cfg, store, plan)
    simulated: list[Task] = []
    status = "finished"
    t0 = time.perf_counter()
    bar = day_progress(err, disable=not progress)
    try:
        with sigterm_interrupts(), bar:
            task_id = bar.add_task("paper", total=len(plan.tasks), info="")
            for t, res in run_tasks(plan.tasks, cfg):
                store.add_day(run_ids[(t.scenario, t.policy)], res)
                plan.days[(t.scenario, t.policy)][t.day] = res
                simulated.append(t)
                if on_result is not None:
                    on_result(t, res)
                bar.update(
                    task_id, advance=1, info=f"{t.scenario} {t.policy} day {t.day}: {res['filled']}/{res['seen']}"
                )
    except KeyboardInterrupt:
        status = "interrupted"
    except BaseException:
        status = "failed"
        raise
    finally:
        for rid in run_ids.values():
            store.finish_run(rid, status)
    return PaperResult(cfg, plan.days, plan.no_model, simulated, status, time.perf_counter() - t0)


@dataclass
class TaskPlan:
    """What a paper run holds already and what it still has to simulate."""

    #: (scenario, policy or BOUND) -> day -> the stored metrics of the wanted days
    days: dict[tuple[str, str], dict[int, dict[str, Any]]]
    #: (scenario, policy or BOUND) -> its paper key
    keys: dict[tuple[str, str], dict[str, Any]]
    #: the missing scenario-days, cheap ones first
    tasks: list[Task]
    #: the scenarios without a NeurADP model
    no_model: set[str]


def plan_tasks(cfg: PaperConfig, store: Any) -> TaskPlan:
    """The stored days of every (scenario, policy) and the tasks of the missing ones."""
    no_model = {s for s in cfg.scenarios if "neuradp" in cfg.policies and cfg.model(s) is None}
    plan = TaskPlan({}, {}, [], no_model)
    for s in cfg.scenarios:
        for p in [*cfg.policies, *([BOUND] if cfg.bound else [])]:
            if p == "neuradp" and s in no_model:
                continue
            key = paper_key(cfg, s, p, _model_version(cfg.model(s)) if p == "neuradp" else None)
            plan.keys[(s, p)] = key
            want = range(cfg.n_bound) if p == BOUND else range(cfg.days)
            have = {d: m for d, m in stored_days(store, s, p, key).items() if d in want}
            plan.days[(s, p)] = have
            plan.tasks.extend(Task(s, p, d) for d in want if d not in have)
    # the bound first (cheap), then the heuristics, the ILP policies last: short tasks finish early
    weight = {BOUND: 0, "myopic-ilp": 2, "neuradp": 3}
    plan.tasks.sort(key=lambda t: (weight.get(t.policy, 1), t.scenario, t.policy, t.day))
    return plan


def start_runs(cfg: PaperConfig, store: Any, plan: TaskPlan) -> dict[tuple[str, str], int]:
    """One recorded run per (scenario, policy) with missing days, tagged with its paper key."""
    from app.version import code_version

    run_ids: dict[tuple[str, str], int] = {}
    for s, p in dict.fromkeys((t.scenario, t.policy) for t in plan.tasks):
        missing = sorted(t.day for t in plan.tasks if (t.scenario, t.policy) == (s, p))
        run_ids[(s, p)] = store.start_run(
            kind="replay",
            policy=p,
            scenario_name=s,
            scenario=cfg.scenario(s).to_dict(),
            seed=cfg.seed,
            days=missing,
            model_version=plan.keys[(s, p)].get("model"),
            code_version=code_version(),
            orders_source=None,
            fleet_source=None,
            params={"paper_key": plan.keys[(s, p)], "jobs": cfg.jobs, "command": "paper"},
        )
    return run_ids
