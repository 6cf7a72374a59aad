"""``sim_client``: generate orders, replay days per policy, and more (``--help`` on each)."""

from __future__ import annotations

import statistics
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from app.domain.layout import LayoutError
from app.domain.params import PRESETS
from sim_client.console import fail, out
from sim_client.paper import paper
from sim_client.replay_cli import load_scenario, replay_cmd
from sim_client.results_cli import results_app
from sim_client.train_cli import train
from sim_client.watch_cli import SERVE_HELP, serve, watch

app = typer.Typer(
    help="Simulator client: generates order days, replays them against dispatch policies, stores results in SQLite.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)
app.command("train")(train)
app.add_typer(results_app, name="results", help="Read stored runs back: list, show RUN, compare RUN RUN [RUN...].")
app.command("watch")(watch)
app.command("serve", help=SERVE_HELP)(serve)
app.command("paper")(paper)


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

    sc = load_scenario(scenario_name)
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


app.command("replay")(replay_cmd)


def main() -> None:  # pragma: no cover - console entry point
    app()


if __name__ == "__main__":
    main()
