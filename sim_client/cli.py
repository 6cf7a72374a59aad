"""``sim_client``: generate orders, replay days per policy, and more (``--help`` on each)."""

from __future__ import annotations

import json
import statistics
import sys
import time
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any, NoReturn

import typer
from rich.console import Console
from rich.table import Table

from app.domain.layout import LayoutError
from app.domain.params import PRESETS, Scenario, ScenarioError, scenario
from sim_client.fleet import FleetError
from sim_client.orders_io import OrdersFileError, parse_column_map
from sim_client.paper import paper
from sim_client.progress import day_progress, sigterm_interrupts
from sim_client.results_cli import results_app
from sim_client.train_cli import train
from sim_client.watch_cli import serve, watch

app = typer.Typer(
    help="Simulator client: generates order days, replays them against dispatch policies, stores results in SQLite.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)
out = Console(width=None if sys.stdout.isatty() else 160)
err = Console(stderr=True)
app.command("train")(train)
app.add_typer(results_app, name="results", help="Read stored runs back: list, show RUN, compare RUN RUN [RUN...].")
app.command("watch")(watch)
app.command("serve")(serve)
app.command("paper")(paper)

USER_ERRORS = (ScenarioError, LayoutError, OrdersFileError, FleetError, ValueError, KeyError, OSError)


def fail(message: str, code: int = 2) -> NoReturn:
    """Print a one-line error and exit non-zero."""
    err.print(f"[bold red]error:[/] {message}", highlight=False, soft_wrap=True)
    raise typer.Exit(code)


class Fmt(StrEnum):
    table = "table"
    json = "json"


def _scenario(spec: str) -> Scenario:
    try:
        return scenario(spec)
    except ScenarioError as exc:
        fail(str(exc))


# ---------------------------------------------------------------------- scenarios
@app.command("scenarios")
def scenarios_cmd() -> None:
    """List the scenario presets (every row of the paper's sensitivity tables)."""
    t = Table("name", "layout", "humans", "AGVs", "cap H/A", "edge min H/A", "max delay", "human-only", "description")
    for name, sc in PRESETS.items():
        t.add_row(
            name,
            sc.layout,
            str(sc.humans),
            str(sc.agvs),
            f"{sc.human_capacity}/{sc.agv_capacity}",
            f"{sc.human_edge_minutes:g}/{sc.agv_edge_minutes:g}",
            f"{sc.max_delay:g}",
            f"{sc.human_only_share:.0%}",
            sc.description,
        )
    out.print(t)


# ---------------------------------------------------------------------- orders
@app.command("orders")
def orders_cmd(
    out_file: Annotated[Path, typer.Option("--out", help="CSV file to write")],
    scenario_name: Annotated[str, typer.Option("--scenario", help="preset name or .toml/.json file")] = "baseline",
    days: Annotated[int, typer.Option(min=1, help="number of days")] = 50,
    seed: Annotated[int, typer.Option(help="generator seed (demand pattern)")] = 0,
    first_day: Annotated[int, typer.Option(min=0, help="index of the first day")] = 0,
) -> None:
    """Generate order days with the paper's arrival model and write them as CSV."""
    from sim_client.arrivals import OrderGenerator
    from sim_client.orders_io import write_orders

    sc = _scenario(scenario_name)
    try:
        gen = OrderGenerator(sc, seed)
        generated = [(d, gen.day(d)) for d in range(first_day, first_day + days)]
        rows = write_orders(out_file, generated, sc.epoch_minutes)
    except (LayoutError, OSError) as exc:
        fail(str(exc))
    counts = [sum(len(e) for e in epochs) for _, epochs in generated]
    sd = statistics.stdev(counts) if len(counts) > 1 else 0.0
    out.print(
        f"wrote {rows} orders for {days} day(s) of scenario {sc.name!r} (seed {seed}) to {out_file}\n"
        f"orders per day: mean {statistics.fmean(counts):.1f} ± {sd:.1f} (min {min(counts)}, max {max(counts)})",
        highlight=False,
    )


# ---------------------------------------------------------------------- replay
def _resolve_policies(spec: str, model: str | None) -> list[str]:
    from app.policies.registry import BENCHMARK_POLICIES, policy_names

    names = [p.strip().lower() for p in spec.split(",") if p.strip()]
    if not names:
        fail("--policy: give a policy name, a comma-separated list, or 'all'")
    out_names: list[str] = []
    for n in names:
        if n == "all":
            if _neuradp_available(model):
                out_names.append("neuradp")
            else:
                err.print("note: NeurADP is not available (no model found), 'all' runs the benchmark policies only")
            out_names.extend(BENCHMARK_POLICIES)
        elif n in policy_names():
            out_names.append(n)
        else:
            fail(f"unknown policy {n!r}: use one of {', '.join(policy_names())} or 'all'")
    seen: set[str] = set()
    return [n for n in out_names if not (n in seen or seen.add(n))]  # type: ignore[func-returns-value]


def _neuradp_available(model: str | None) -> bool:
    try:
        from app.policies.neuradp.policy import NeurADPPolicy  # noqa: F401
    except ImportError:
        return False
    try:
        from app.policies.neuradp.policy import default_model_path

        return Path(model).exists() if model else default_model_path().exists()
    except ImportError:
        return model is not None and Path(model).exists()


@app.command("replay")
def replay_cmd(
    days: Annotated[int, typer.Option(min=1, help="number of days to replay")] = 50,
    policy: Annotated[
        str, typer.Option(help="neuradp, myopic-ilp, hf-20/40/60, rf-20/40/60, greedy, hold; a comma list; or all")
    ] = "all",
    scenario_name: Annotated[str, typer.Option("--scenario", help="preset name or .toml/.json file")] = "baseline",
    semantics: Annotated[
        str | None,
        typer.Option(help="how the floor is played: project (default) or authors (the authors' simulator); overrides the scenario's"),
    ] = None,
    seed: Annotated[int, typer.Option(help="generator seed (demand pattern); test days are day indices < 500,000")] = 0,
    first_day: Annotated[int, typer.Option(min=0, max=499_999, help="index of the first test day (test days are < 500,000)")] = 0,
    orders: Annotated[Path | None, typer.Option(help="replay recorded orders from this CSV")] = None,
    columns: Annotated[
        str | None, typer.Option(help="map CSV columns, e.g. 'epoch=slot,minute=t,pickup_node=loc'")
    ] = None,
    fleet: Annotated[Path | None, typer.Option(help="starting fleet per day (JSON)")] = None,
    jobs: Annotated[int, typer.Option(min=1, help="days simulated in parallel processes (with --ray: the most Ray workers, default one per CPU of the runtime)")] = 1,
    fmt: Annotated[Fmt, typer.Option("--format", help="table or json (on stdout)")] = Fmt.table,
    db: Annotated[str | None, typer.Option(help="results database (SQLAlchemy URL); default var/dispatch.db")] = None,
    no_db: Annotated[bool, typer.Option("--no-db", help="do not record the run")] = False,
    time_limit: Annotated[float, typer.Option(min=0.001, help="decision time limit per epoch, seconds (ILP policies: the search gets what enumeration and scoring leave)")] = 1.0,
    model: Annotated[
        str | None,
        typer.Option(help="NeurADP model file (default: the shipped model); over --url the server loads the file of that name from its model folder"),
    ] = None,
    hold_reward: Annotated[
        str, typer.Option(help="Myopic-ILP hold score: zero, or route (= -minutes left on the current route)")
    ] = "zero",
    transport: Annotated[
        str,
        typer.Option(help="embedded (the service app in-process), http (needs --url), or direct (policies called in-process, no service)"),
    ] = "embedded",
    url: Annotated[str | None, typer.Option(help="drive a running service over HTTP, e.g. http://127.0.0.1:8000")] = None,
    use_ray: Annotated[
        bool, typer.Option("--ray", help="run the days as Ray tasks: a local Ray runtime, or the cluster of --ray-address")
    ] = False,
    ray_address: Annotated[
        str | None, typer.Option(help="with --ray: the cluster to run on, e.g. ray://HEAD:10001 or auto (default: start a local runtime)")
    ] = None,
) -> None:
    """Replay days per policy and print the paper-style comparison; every finished day is stored."""
    from sim_client.replay import (
        TEST_DAY_LIMIT,
        ReplaySpec,
        batch_gc,
        close_dispatchers,
        day_source,
        orders_source,
        pct_increase,
        run_replay,
        summarise,
        use_policies,
    )

    sc = _scenario(scenario_name)
    if semantics is not None:
        try:
            sc = sc.replace(semantics=semantics)
        except ScenarioError as exc:
            fail(f"--semantics: {exc}")
    names = _resolve_policies(policy, model)
    if hold_reward not in ("zero", "route"):
        fail(f"--hold-reward must be 'zero' or 'route', got {hold_reward!r}")
    if url:
        transport = "http"
    if transport not in ("embedded", "http", "direct"):
        fail(f"--transport must be embedded, http or direct, got {transport!r}")
    if transport == "http" and not url:
        fail("--transport http needs --url http://HOST:PORT")
    if transport != "direct" and hold_reward != "zero":
        fail("--hold-reward is an experiment option of the direct transport (add --transport direct)")
    if ray_address and not use_ray:
        fail("--ray-address needs --ray")
    if orders is None and first_day + days > TEST_DAY_LIMIT:
        fail(f"--first-day {first_day} --days {days}: test days are day indices below {TEST_DAY_LIMIT:,} (from there on they are training's evaluation days)")
    kwargs: dict[str, dict[str, Any]] = {"myopic-ilp": {"time_limit_s": time_limit, "hold_reward": hold_reward}}
    kwargs["neuradp"] = {"time_limit_s": time_limit, **({"model_path": model} if model else {})}
    try:
        spec = ReplaySpec(
            scenario=sc,
            policies=names,
            days=days,
            seed=seed,
            first_day=first_day,
            orders_file=str(orders) if orders else None,
            fleet_file=str(fleet) if fleet else None,
            columns=parse_column_map(columns),
            policy_kwargs=kwargs,
            transport=transport,
            url=url,
        )
        source = day_source(spec)  # parses and validates every input before anything is written
        from app.policies.base import Policy
        from app.policies.registry import make_policy

        # refuses a mismatched model early; without --model NeurADP takes the scenario's own shipped model
        made: dict[str, Policy] = {n: make_policy(n, **kwargs.get(n, {}), **({"scenario": sc} if n == "neuradp" else {})) for n in names}
        use_policies(spec, made)
    except USER_ERRORS as exc:
        fail(str(exc).strip("'\""))
    model_version = getattr(made.get("neuradp"), "model_version", None)
    ray_started = False
    if use_ray:
        from sim_client.ray_runner import RayUnavailable, connect

        try:  # before any run is recorded: an unreachable cluster leaves nothing behind
            ray_started = connect(ray_address)
        except RayUnavailable as exc:
            fail(str(exc))

    store = None
    run_ids: dict[str, int] = {}
    if not no_db:
        try:
            from app.db.results import ResultsStore
            from app.settings import database_url_or_default
            from app.version import code_version

            store = ResultsStore(database_url_or_default(db))
            for n in names:
                run_ids[n] = store.start_run(
                    kind="replay",
                    policy=n,
                    scenario_name=sc.name,
                    scenario=sc.to_dict(),
                    seed=None if orders else seed,
                    days=source.day_ids(),
                    model_version=model_version if n == "neuradp" else None,
                    code_version=code_version(),
                    orders_source=orders_source(spec),
                    fleet_source=str(fleet.resolve()) if fleet else None,
                    params={
                        "time_limit_s": time_limit,
                        "jobs": jobs,
                        "hold_reward": hold_reward,
                        "first_day": first_day,
                        "transport": transport,
                        "url": url,
                        "ray": (ray_address or "local") if use_ray else None,
                    },
                )
        except Exception as exc:  # an unusable --db URL is a user error
            fail(f"results database {db or 'default'}: {str(exc).splitlines()[0]}")

    results: dict[str, dict[int, Any]] = {n: {} for n in names}
    status = "finished"
    batch_gc()  # a throughput job: fewer garbage-collector passes (the pool's processes inherit it)
    t0 = time.perf_counter()
    progress = day_progress(err, disable=not err.is_terminal and fmt is Fmt.json)
    try:
        with sigterm_interrupts(), progress:
            task = progress.add_task("replay", total=days * len(names), info="")
            if use_ray:
                from sim_client.ray_runner import run_replay_ray

                days_iter = run_replay_ray(spec, jobs=jobs if jobs > 1 else None)
            else:
                days_iter = run_replay(spec, jobs=jobs)
            for pol, i, res in days_iter:
                results[pol][i] = res
                if store is not None:
                    store.add_day(run_ids[pol], res.to_dict())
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
        if store is not None:
            for n in names:
                store.finish_run(run_ids[n], status)
    wall = time.perf_counter() - t0

    summaries = {n: summarise(n, [results[n][i] for i in sorted(results[n])]) for n in names if results[n]}
    ref = "neuradp" if "neuradp" in summaries else (names[0] if names else None)
    if fmt is Fmt.json:
        payload = {
            "scenario": sc.to_dict(),
            "seed": None if orders else seed,
            "orders": orders_source(spec),
            "status": status,
            "wall_s": wall,
            "run_ids": run_ids,
            "reference": ref,
            "policies": {
                n: {
                    **s.as_dict(),
                    "pct_increase_of_reference": pct_increase(summaries[ref], s) if ref in summaries else None,
                    "per_day": [results[n][i].to_dict() for i in sorted(results[n])],
                }
                for n, s in summaries.items()
            },
        }
        sys.stdout.write(json.dumps(payload, indent=2) + "\n")
    else:
        t = Table(title=f"{sc.name}: {days} day(s), seed {seed if not orders else '-'}, {wall:.0f} s")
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
        if run_ids:
            out.print(f"stored as run(s) {', '.join(f'{n}={r}' for n, r in run_ids.items())} in {store.url if store else ''}")
    if status == "interrupted":
        raise typer.Exit(130)
    if status == "failed":
        raise typer.Exit(1)


def main() -> None:  # pragma: no cover - console entry point
    app()
