"""``sim_client results``: read stored replay and training runs back (list, show, compare).

Errors are one line on stderr: exit code 1 for an unknown run, 2 for a database that
cannot be opened (bad URL, missing file or driver) or bad arguments.
"""

from __future__ import annotations

import json
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.table import Table

from sim_client.console import EXIT_USAGE, OutputFormat, fail, report_console

if TYPE_CHECKING:  # the database layer (SQLAlchemy, Alembic) loads only when a command runs
    from app.db.results import ResultsStore

EXIT_NOT_FOUND = 1
EXIT_DATABASE = EXIT_USAGE

results_app = typer.Typer(
    help="Read stored replay and training runs back: list, show, compare.",
    no_args_is_help=True,
    add_completion=False,
)


DbOption = Annotated[
    str | None,
    typer.Option(
        "--db",
        help="Results database (any SQLAlchemy URL). Default: $DISPATCH_DATABASE_URL, else ./var/dispatch.db.",
        show_default=False,
    ),
]
FormatOption = Annotated[OutputFormat, typer.Option("--format", help="table (Rich) or json (on stdout).")]


def _open(db: str | None) -> ResultsStore:
    """The store at ``db``; a SQLite file must already exist (reading never creates a database)."""
    from app.db.results import ResultsStore
    from app.db.session import DatabaseUnavailable, sqlite_file_path
    from app.settings import default_database_url

    url = db or default_database_url()
    try:
        path = sqlite_file_path(url)
    except Exception as exc:
        fail(f"invalid database URL {url!r}: {exc}", EXIT_DATABASE)
    if path is not None and not path.is_file():
        fail(f"no results database at {path} (run `sim_client replay` first, or pass --db)", EXIT_DATABASE)
    try:
        return ResultsStore(url)
    except DatabaseUnavailable as exc:
        fail(str(exc), EXIT_DATABASE)


def _load(store: ResultsStore, run_id: int) -> dict[str, Any]:
    run = store.get_run(run_id)
    if run is None:
        fail(f"no run with id {run_id} in {store.url}", EXIT_NOT_FOUND)
    return run


def _num(value: float | None, digits: int = 2, suffix: str = "") -> str:
    return "–" if value is None else f"{value:,.{digits}f}{suffix}"


def _filled(summary: dict[str, Any]) -> str:
    if summary["filled_mean"] is None:
        return "–"
    return f"{summary['filled_mean']:,.2f} ± {summary['filled_stdev']:,.2f}"


def _started(iso: str | None) -> str:
    return "–" if iso is None else iso[:19].replace("T", " ")


def _print_json(data: Any) -> None:
    typer.echo(json.dumps(data, indent=2, ensure_ascii=False))


def _scenario_label(run: dict[str, Any]) -> str:
    label = run["scenario_name"]
    if run.get("orders_source"):
        label += " (recorded orders)"
    return label


@results_app.command("list")
def list_runs(
    db: DbOption = None,
    fmt: FormatOption = OutputFormat.table,
    limit: Annotated[int, typer.Option("--limit", min=1, help="At most this many runs, latest first.")] = 50,
    kind: Annotated[str | None, typer.Option("--kind", help="Only replay or train runs.")] = None,
) -> None:
    """List the latest runs with their headline figures."""
    if kind is not None and kind not in ("replay", "train"):
        fail(f"--kind must be replay or train, got {kind!r}", EXIT_DATABASE)
    store = _open(db)
    runs = store.list_runs(limit=limit, kind=kind)
    if fmt is OutputFormat.json:
        _print_json(runs)
        return
    console = report_console()
    if not runs:
        console.print(f"No runs in {store.url}.")
        return
    table = Table(title=f"Runs in {store.url}")
    for name, justify in (
        ("id", "right"),
        ("kind", "left"),
        ("policy", "left"),
        ("scenario", "left"),
        ("days done", "right"),
        ("filled (mean ± sd)", "right"),
        ("status", "left"),
        ("started (UTC)", "left"),
    ):
        table.add_column(name, justify=justify)  # type: ignore[arg-type]
    for run in runs:
        table.add_row(
            str(run["id"]),
            run["kind"],
            run["policy"],
            _scenario_label(run),
            f"{run['days_done']}/{len(run['days'])}",
            _filled(run["summary"]),
            run["status"],
            _started(run["started_at"]),
        )
    console.print(table)


def _summary_rows(summary: dict[str, Any]) -> list[tuple[str, str]]:
    return [
        ("days", str(summary["days"])),
        ("orders seen (mean)", _num(summary["seen_mean"])),
        ("filled (mean ± sd)", _filled(summary)),
        ("filled, % of seen", _num(summary["filled_pct_of_seen"], suffix=" %")),
        ("mean delivery time", _num(summary["mean_delivery_minutes"], suffix=" min")),
        ("mean AGV battery", _num(summary["mean_agv_battery"])),
    ]


@results_app.command("show")
def show_run(
    run_id: Annotated[int, typer.Argument(metavar="RUN", help="Run id (see `results list`).")],
    db: DbOption = None,
    fmt: FormatOption = OutputFormat.table,
) -> None:
    """Show one run: its parameters, every day's figures and the summary."""
    store = _open(db)
    run = _load(store, run_id)
    if fmt is OutputFormat.json:
        _print_json(run)
        return
    console = report_console()
    console.print(_meta_table(run))
    if run["day_results"]:
        console.print(_days_table(run))
    if run["training_evals"]:
        console.print(_evals_table(run))
    summary = Table(title="Summary", show_header=False)
    summary.add_column("figure", style="bold")
    summary.add_column("value", justify="right")
    for figure, value in _summary_rows(run["summary"]):
        summary.add_row(figure, value)
    console.print(summary)


def _meta_table(run: dict[str, Any]) -> Table:
    """A run's parameters: what it replayed or trained, with which versions, when, how it ended."""
    meta = Table(title=f"Run {run['id']}", show_header=False)
    meta.add_column("field", style="bold")
    meta.add_column("value")
    days = run["days"]
    planned = (
        f"{len(days)} ({days[0]}–{days[-1]})" if days and days == list(range(days[0], days[-1] + 1)) else str(days)
    )
    for field, value in (
        ("kind", run["kind"]),
        ("policy", run["policy"]),
        ("scenario", run["scenario_name"]),
        ("seed", "–" if run["seed"] is None else str(run["seed"])),
        ("days planned", planned),
        ("days done", str(run["days_done"])),
        ("model version", run["model_version"] or "–"),
        ("code version", run["code_version"]),
        ("orders", run["orders_source"] or "generated"),
        ("fleet", run["fleet_source"] or "scenario default"),
        ("status", run["status"]),
        ("started (UTC)", _started(run["started_at"])),
        ("finished (UTC)", _started(run["finished_at"])),
        ("params", json.dumps(run["params"], sort_keys=True)),
    ):
        meta.add_row(field, value)
    return meta


def _days_table(run: dict[str, Any]) -> Table:
    """One row per stored day of a run."""
    per_day = Table(title="Days")
    for name in ("day", "seen", "accepted", "filled", "% of seen", "mean delivery (min)", "mean AGV battery"):
        per_day.add_column(name, justify="right")
    for d in run["day_results"]:
        pct = 100.0 * d["filled"] / d["seen"] if d["seen"] else None
        per_day.add_row(
            str(d["day"]),
            str(d["seen"]),
            str(d["accepted"]),
            str(d["filled"]),
            _num(pct),
            _num(d["mean_delivery_minutes"]),
            _num(d["mean_agv_battery"]),
        )
    return per_day


def _evals_table(run: dict[str, Any]) -> Table:
    """One row per held-out evaluation of a training run."""
    evals = Table(title="Training evaluations")
    for name in ("training day", "eval filled (mean)", "loss"):
        evals.add_column(name, justify="right")
    for e in run["training_evals"]:
        evals.add_row(str(e["training_day"]), _num(e["eval_filled_mean"]), _num(e["loss"], digits=4))
    return evals


@results_app.command("compare")
def compare_runs(
    run_ids: Annotated[
        list[int], typer.Argument(metavar="RUN RUN [RUN...]", help="Two or more run ids; the first is the baseline.")
    ],
    db: DbOption = None,
    fmt: FormatOption = OutputFormat.table,
) -> None:
    """Compare runs side by side, with the paper's "% increase" over the first run."""
    from app.db.results import percent_increase

    if len(run_ids) < 2:
        fail("compare needs at least two run ids", EXIT_DATABASE)
    store = _open(db)
    runs = [_load(store, run_id) for run_id in run_ids]
    baseline = runs[0]
    base_days = sorted(d["day"] for d in baseline["day_results"])
    same_days = all(sorted(d["day"] for d in r["day_results"]) == base_days for r in runs[1:])
    increases = [percent_increase(r["summary"], baseline["summary"]) for r in runs]
    if fmt is OutputFormat.json:
        _print_json(_comparison(runs, increases, same_days))
        return
    console = report_console()
    table = Table(title=f"Runs compared (baseline: run {baseline['id']})")
    table.add_column("", style="bold")
    for r in runs:
        table.add_column(f"run {r['id']}", justify="right")
    table.add_row("policy", *(r["policy"] for r in runs))
    table.add_row("scenario", *(_scenario_label(r) for r in runs))
    table.add_row("status", *(r["status"] for r in runs))
    for i, (figure, _) in enumerate(_summary_rows(baseline["summary"])):
        table.add_row(figure, *(_summary_rows(r["summary"])[i][1] for r in runs))
    table.add_row(
        f"% increase over run {baseline['id']}",
        "–",
        *("–" if inc is None else f"{inc:+.2f} %" for inc in increases[1:]),
    )
    console.print(table)
    console.print(f'"% increase" over run {baseline["id"]} = (mean filled − its mean filled) / mean orders seen × 100.')
    if not same_days:
        console.print("[bold yellow]Warning:[/] the runs cover different days; the comparison is not like for like.")


def _comparison(runs: list[dict[str, Any]], increases: list[float | None], same_days: bool) -> dict[str, Any]:
    """The JSON of ``results compare``: each run's summary and its "% increase" over the first."""
    return {
        "baseline_run": runs[0]["id"],
        "same_days": same_days,
        "runs": [
            {
                "id": r["id"],
                "kind": r["kind"],
                "policy": r["policy"],
                "scenario_name": r["scenario_name"],
                "status": r["status"],
                "days_done": r["days_done"],
                "summary": r["summary"],
                "percent_increase": inc,
            }
            for r, inc in zip(runs, increases, strict=True)
        ],
    }
