"""``sim_client replay``: replay days per policy, record them, print the paper-style comparison.

The command's flags become one validated :class:`ReplayOptions`; the command then builds the
replay's spec and policies, connects Ray if asked, records the runs, replays the days and renders
the table (or JSON).
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.table import Table

from app.domain.layout import LayoutError
from app.domain.params import Scenario, ScenarioError, scenario
from app.settings import database_url_or_default
from sim_client.console import EXIT_INTERRUPTED, OutputFormat, err, fail, out
from sim_client.fleet import FleetError
from sim_client.orders_io import OrdersFileError, parse_column_map
from sim_client.progress import day_progress, sigterm_interrupts
from sim_client.transports import Transport

if TYPE_CHECKING:
    from app.db.results import ResultsStore
    from app.policies.base import Policy
    from sim_client.replay import PolicySummary
    from sim_client.simulator import DayResult
    from sim_client.spec import DaySource, ReplaySpec

#: what a bad input raises while the replay is set up: a one-line error, exit code 2
USER_ERRORS = (ScenarioError, LayoutError, OrdersFileError, FleetError, ValueError, KeyError, OSError)


class HoldReward(StrEnum):
    """Myopic-ILP's score of a hold."""

    zero = "zero"
    #: minus the minutes left on the worker's current route
    route = "route"


def load_scenario(spec: str) -> Scenario:
    """The scenario ``spec`` (a preset name or a .toml/.json file), or a one-line error."""
    try:
        return scenario(spec)
    except ScenarioError as exc:
        fail(str(exc))


# ---------------------------------------------------------------------- options
@dataclass(frozen=True)
class ReplayOptions:
    """Every option of ``sim_client replay``, validated (:meth:`from_flags`)."""

    scenario: Scenario
    policies: list[str]
    days: int
    seed: int
    first_day: int
    orders: Path | None
    columns: str | None
    fleet: Path | None
    jobs: int
    fmt: OutputFormat
    db: str | None
    no_db: bool
    time_limit: float
    model: str | None
    hold_reward: HoldReward
    transport: Transport
    url: str | None
    use_ray: bool
    ray_address: str | None

    @classmethod
    def from_flags(
        cls,
        *,
        scenario_name: str,
        semantics: str | None,
        policy: str,
        hold_reward: str,
        transport: str,
        **flags: Any,
    ) -> ReplayOptions:
        """The options of the command's flags; a flag that cannot be used is a one-line error (exit code 2)."""
        from sim_client.spec import TEST_DAY_LIMIT

        sc = load_scenario(scenario_name)
        if semantics is not None:
            try:
                sc = sc.replace(semantics=semantics)
            except ScenarioError as exc:
                fail(f"--semantics: {exc}")
        names = resolve_policies(policy, flags["model"])
        if hold_reward not in HoldReward.__members__:
            fail(f"--hold-reward must be 'zero' or 'route', got {hold_reward!r}")
        if flags["url"]:
            transport = Transport.http.value
        if transport not in Transport.__members__:
            fail(f"--transport must be embedded, http or direct, got {transport!r}")
        if transport == Transport.http and not flags["url"]:
            fail("--transport http needs --url http://HOST:PORT")
        if transport != Transport.direct and hold_reward != HoldReward.zero:
            fail("--hold-reward is an experiment option of the direct transport (add --transport direct)")
        if flags["ray_address"] and not flags["use_ray"]:
            fail("--ray-address needs --ray")
        first_day, days = flags["first_day"], flags["days"]
        if flags["orders"] is None and first_day + days > TEST_DAY_LIMIT:
            fail(
                f"--first-day {first_day} --days {days}: test days are day indices below {TEST_DAY_LIMIT:,} "
                "(from there on they are training's evaluation days)"
            )
        return cls(
            scenario=sc, policies=names, hold_reward=HoldReward(hold_reward), transport=Transport(transport), **flags
        )

    @property
    def recorded_seed(self) -> int | None:
        """The order seed of the replayed days (None: recorded orders)."""
        return None if self.orders else self.seed

    def policy_kwargs(self) -> dict[str, dict[str, Any]]:
        """The options each policy is built with."""
        neuradp: dict[str, Any] = {
            "time_limit_s": self.time_limit,
            **({"model_path": self.model} if self.model else {}),
        }
        return {
            "myopic-ilp": {"time_limit_s": self.time_limit, "hold_reward": self.hold_reward.value},
            "neuradp": neuradp,
        }

    def spec(self) -> ReplaySpec:
        """The replay these options define."""
        from sim_client.spec import ReplaySpec

        return ReplaySpec(
            scenario=self.scenario,
            policies=self.policies,
            days=self.days,
            seed=self.seed,
            first_day=self.first_day,
            orders_file=str(self.orders) if self.orders else None,
            fleet_file=str(self.fleet) if self.fleet else None,
            columns=parse_column_map(self.columns),
            policy_kwargs=self.policy_kwargs(),
            transport=self.transport,
            url=self.url,
        )

    def run_params(self) -> dict[str, Any]:
        """The ``params`` a recorded run keeps of these options."""
        return {
            "time_limit_s": self.time_limit,
            "jobs": self.jobs,
            "hold_reward": self.hold_reward.value,
            "first_day": self.first_day,
            "transport": self.transport.value,
            "url": self.url,
            "ray": (self.ray_address or "local") if self.use_ray else None,
        }


def resolve_policies(spec: str, model: str | None) -> list[str]:
    """The policy names of ``--policy`` (a name, a comma list or 'all'), each once, or a one-line error."""
    from app.policies.registry import BENCHMARK_POLICIES, policy_names

    names = [p.strip().lower() for p in spec.split(",") if p.strip()]
    if not names:
        fail("--policy: give a policy name, a comma-separated list, or 'all'")
    out_names: list[str] = []
    for n in names:
        if n == "all":
            if neuradp_available(model):
                out_names.append("neuradp")
            else:
                err.print("note: NeurADP is not available (no model found), 'all' runs the benchmark policies only")
            out_names.extend(BENCHMARK_POLICIES)
        elif n in policy_names():
            out_names.append(n)
        else:
            fail(f"unknown policy {n!r}: use one of {', '.join(policy_names())} or 'all'")
    return list(dict.fromkeys(out_names))


def neuradp_available(model: str | None) -> bool:
    """Whether NeurADP can run: torch is installed and the model file (default: the shipped one) exists."""
    try:
        from app.policies.neuradp.policy import NeurADPPolicy  # noqa: F401
    except ImportError:
        return False
    try:
        from app.policies.neuradp.policy import default_model_path

        return Path(model).exists() if model else default_model_path().exists()
    except ImportError:
        return model is not None and Path(model).exists()


# ---------------------------------------------------------------------- steps
def build_replay(opts: ReplayOptions) -> tuple[ReplaySpec, DaySource, dict[str, Policy]]:
    """The spec, its parsed inputs and its policies (this process's context keeps them); a bad input is a
    one-line error before anything is written."""
    from sim_client.policies import build_policies, process_context

    try:
        spec = opts.spec()
        context = process_context()
        source = context.source(spec)  # parses and validates every input before anything is written
        made = build_policies(spec)  # refuses a mismatched model early
        context.adopt(spec, made)
    except USER_ERRORS as exc:
        fail(str(exc).strip("'\""))
    return spec, source, made


def connect_ray(opts: ReplayOptions) -> bool:
    """Connect to Ray when asked (before any run is recorded: an unreachable cluster leaves nothing behind);
    True when this call started the connection."""
    if not opts.use_ray:
        return False
    from sim_client.ray_runner import RayUnavailable, connect

    try:
        return connect(opts.ray_address)
    except RayUnavailable as exc:
        fail(str(exc))


@dataclass
class Recording:
    """The results database and the run of each policy (empty with ``--no-db``)."""

    store: ResultsStore | None
    run_ids: dict[str, int]

    def add_day(self, policy: str, res: DayResult) -> None:
        if self.store is not None:
            self.store.add_day(self.run_ids[policy], res.to_dict())

    def finish(self, status: str) -> None:
        if self.store is not None:
            for run_id in self.run_ids.values():
                self.store.finish_run(run_id, status)


def start_runs(opts: ReplayOptions, spec: ReplaySpec, source: DaySource, made: dict[str, Policy]) -> Recording:
    """Start one recorded run per policy (none with ``--no-db``); an unusable ``--db`` is a one-line error."""
    if opts.no_db:
        return Recording(None, {})
    from sim_client.replay import orders_source

    model_version = getattr(made.get("neuradp"), "model_version", None)
    try:
        from app.db.results import ResultsStore
        from app.version import code_version

        store = ResultsStore(database_url_or_default(opts.db))
        run_ids: dict[str, int] = {}
        for n in opts.policies:
            run_ids[n] = store.start_run(
                kind="replay",
                policy=n,
                scenario_name=opts.scenario.name,
                scenario=opts.scenario.to_dict(),
                seed=opts.recorded_seed,
                days=source.day_ids(),
                model_version=model_version if n == "neuradp" else None,
                code_version=code_version(),
                orders_source=orders_source(spec),
                fleet_source=str(opts.fleet.resolve()) if opts.fleet else None,
                params=opts.run_params(),
            )
    except Exception as exc:  # an unusable --db URL is a user error
        fail(f"results database {opts.db or 'default'}: {str(exc).splitlines()[0]}")
    return Recording(store, run_ids)


@dataclass
class ReplayRun:
    """What the replay produced: policy -> day index -> result, how it ended, its wall time."""

    results: dict[str, dict[int, DayResult]]
    status: str
    wall_s: float


def replay_days(opts: ReplayOptions, spec: ReplaySpec, recording: Recording, ray_started: bool) -> ReplayRun:
    """Replay every day, recording each as it finishes; Ctrl-C keeps the finished days; then close the
    decision makers, the Ray connection this command started and the runs."""
    from sim_client.replay import batch_gc, close_dispatchers

    results: dict[str, dict[int, DayResult]] = {n: {} for n in opts.policies}
    status = "finished"
    batch_gc()  # a throughput job: fewer garbage-collector passes (the pool's processes inherit it)
    t0 = time.perf_counter()
    progress = day_progress(err, disable=not err.is_terminal and opts.fmt is OutputFormat.json)
    try:
        with sigterm_interrupts(), progress:
            task = progress.add_task("replay", total=opts.days * len(opts.policies), info="")
            for pol, i, res in _days(opts, spec):
                results[pol][i] = res
                recording.add_day(pol, res)
                progress.update(task, advance=1, info=f"{pol} day {res.day}: filled {res.filled}/{res.seen}")
    except KeyboardInterrupt:
        status = "interrupted"
        err.print("interrupted: the days already finished are kept")
    except Exception as exc:  # the service refused a request or could not be reached
        status = "failed"
        err.print(f"[bold red]error:[/] {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}")
    finally:
        close_dispatchers()
        if ray_started:
            from sim_client.ray_runner import shutdown

            shutdown()
        recording.finish(status)
    return ReplayRun(results, status, time.perf_counter() - t0)


def _days(opts: ReplayOptions, spec: ReplaySpec) -> Any:
    """The days as they finish: on Ray, or in this process and its pool."""
    if opts.use_ray:
        from sim_client.ray_runner import run_replay_ray

        return run_replay_ray(spec, jobs=opts.jobs if opts.jobs > 1 else None)
    from sim_client.replay import run_replay

    return run_replay(spec, jobs=opts.jobs)


# ---------------------------------------------------------------------- output
def summaries_of(run: ReplayRun, policies: list[str]) -> tuple[dict[str, PolicySummary], str | None]:
    """Each policy's summary (those with days) and the reference policy of the "% incr." column."""
    from sim_client.replay import summarise

    results = run.results
    summaries = {n: summarise(n, [results[n][i] for i in sorted(results[n])]) for n in policies if results[n]}
    ref = "neuradp" if "neuradp" in summaries else (policies[0] if policies else None)
    return summaries, ref


def render_json(opts: ReplayOptions, spec: ReplaySpec, run: ReplayRun, recording: Recording) -> None:
    """The replay as JSON on stdout."""
    from sim_client.replay import orders_source, pct_increase

    summaries, ref = summaries_of(run, opts.policies)
    payload = {
        "scenario": opts.scenario.to_dict(),
        "seed": opts.recorded_seed,
        "orders": orders_source(spec),
        "status": run.status,
        "wall_s": run.wall_s,
        "run_ids": recording.run_ids,
        "reference": ref,
        "policies": {
            n: {
                **s.as_dict(),
                "pct_increase_of_reference": pct_increase(summaries[ref], s) if ref in summaries else None,
                "per_day": [run.results[n][i].to_dict() for i in sorted(run.results[n])],
            }
            for n, s in summaries.items()
        },
    }
    sys.stdout.write(json.dumps(payload, indent=2) + "\n")


def render_table(opts: ReplayOptions, run: ReplayRun, recording: Recording) -> None:
    """The paper-style comparison table on stdout, and where the runs are stored."""
    from sim_client.replay import pct_increase

    summaries, ref = summaries_of(run, opts.policies)
    sc = opts.scenario
    t = Table(title=f"{sc.name}: {opts.days} day(s), seed {opts.seed if not opts.orders else '-'}, {run.wall_s:.0f} s")
    floor = sc.disruptions is not None
    cols = ["policy", "days", "seen", "filled (mean ± sd)", "% seen", "delivery min", "AGV battery %"]
    if floor:  # the real floor: what it cost and whether any battery ran flat
        cols += ["late", "cancelled", "AGVs < 0 %", "lowest AGV %"]
    for col in cols:
        t.add_column(col, justify="right" if col != "policy" else "left")
    if ref:
        t.add_column(f"% incr. {ref}", justify="right")
    for n, s in summaries.items():
        row = [
            n,
            str(s.days),
            f"{s.seen_mean:,.2f}",
            f"{s.filled_mean:,.2f} ± {s.filled_std:.2f}",
            f"{s.filled_pct:.2f}",
            f"{s.delivery_mean:.2f}",
            f"{s.agv_battery_mean:.2f}",
        ]
        if floor:
            row += [f"{s.late:,}", f"{s.cancelled:,}", f"{s.agvs_below_zero:,}", f"{s.min_agv_battery:.2f}"]
        if ref:
            row.append("-" if n == ref else f"{pct_increase(summaries[ref], s):+.2f}")
        t.add_row(*row)
    out.print(t)
    if recording.run_ids:
        where = recording.store.url if recording.store else ""
        out.print(f"stored as run(s) {', '.join(f'{n}={r}' for n, r in recording.run_ids.items())} in {where}")


# ---------------------------------------------------------------------- the command
Days = Annotated[int, typer.Option(min=1, help="number of days to replay")]
PolicyFlag = Annotated[
    str, typer.Option(help="neuradp, myopic-ilp, hf-20/40/60, rf-20/40/60, greedy, hold; a comma list; or all")
]
ScenarioFlag = Annotated[str, typer.Option("--scenario", help="preset name or .toml/.json file")]
Semantics = Annotated[
    str | None,
    typer.Option(
        help="how the floor is played: project (default) or authors (the authors' simulator); overrides the scenario's"
    ),
]
Seed = Annotated[int, typer.Option(help="generator seed (demand pattern); test days are day indices < 500,000")]
FirstDay = Annotated[
    int, typer.Option(min=0, max=499_999, help="index of the first test day (test days are < 500,000)")
]
Orders = Annotated[Path | None, typer.Option(help="replay recorded orders from this CSV")]
Columns = Annotated[str | None, typer.Option(help="map CSV columns, e.g. 'epoch=slot,minute=t,pickup_node=loc'")]
FleetFlag = Annotated[Path | None, typer.Option(help="starting fleet per day (JSON)")]
Jobs = Annotated[
    int,
    typer.Option(
        min=1,
        help="days simulated in parallel processes (with --ray: the most Ray workers, default one per CPU of the "
        "runtime)",
    ),
]
Format = Annotated[OutputFormat, typer.Option("--format", help="table or json (on stdout)")]
Db = Annotated[str | None, typer.Option(help="results database (SQLAlchemy URL); default var/dispatch.db")]
NoDb = Annotated[bool, typer.Option("--no-db", help="do not record the run")]
TimeLimit = Annotated[
    float,
    typer.Option(
        min=0.001,
        help="decision time limit per epoch, seconds (ILP policies: the search gets what enumeration and scoring "
        "leave)",
    ),
]
Model = Annotated[
    str | None,
    typer.Option(
        help="NeurADP model file (default: the shipped model); over --url the server loads the file of that name "
        "from its model folder"
    ),
]
HoldRewardFlag = Annotated[
    str, typer.Option(help="Myopic-ILP hold score: zero, or route (= -minutes left on the current route)")
]
TransportFlag = Annotated[
    str,
    typer.Option(
        help="embedded (the service app in-process), http (needs --url), or direct (policies called in-process, "
        "no service)"
    ),
]
Url = Annotated[str | None, typer.Option(help="drive a running service over HTTP, e.g. http://127.0.0.1:8000")]
UseRay = Annotated[
    bool, typer.Option("--ray", help="run the days as Ray tasks: a local Ray runtime, or the cluster of --ray-address")
]
RayAddress = Annotated[
    str | None,
    typer.Option(
        help="with --ray: the cluster to run on, e.g. ray://HEAD:10001 or auto (default: start a local runtime)"
    ),
]


def replay_cmd(
    days: Days = 50,
    policy: PolicyFlag = "all",
    scenario_name: ScenarioFlag = "baseline",
    semantics: Semantics = None,
    seed: Seed = 0,
    first_day: FirstDay = 0,
    orders: Orders = None,
    columns: Columns = None,
    fleet: FleetFlag = None,
    jobs: Jobs = 1,
    fmt: Format = OutputFormat.table,
    db: Db = None,
    no_db: NoDb = False,
    time_limit: TimeLimit = 1.0,
    model: Model = None,
    hold_reward: HoldRewardFlag = "zero",
    transport: TransportFlag = "embedded",
    url: Url = None,
    use_ray: UseRay = False,
    ray_address: RayAddress = None,
) -> None:
    """Replay days per policy and print the paper-style comparison; every finished day is stored."""
    opts = ReplayOptions.from_flags(**locals())
    spec, source, made = build_replay(opts)
    ray_started = connect_ray(opts)
    recording = start_runs(opts, spec, source, made)
    run = replay_days(opts, spec, recording, ray_started)
    if opts.fmt is OutputFormat.json:
        render_json(opts, spec, run, recording)
    else:
        render_table(opts, run, recording)
    if run.status == "interrupted":
        raise typer.Exit(EXIT_INTERRUPTED)
    if run.status == "failed":
        raise typer.Exit(1)
