"""The ``sim_client paper`` command, and the command line it writes into the docs."""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Any

import typer

from app.domain.semantics import SEMANTICS
from app.settings import database_url_or_default
from sim_client.console import EXIT_INTERRUPTED, err, fail
from sim_client.paper.config import (
    FLOOR_SCENARIOS,
    PAPER_POLICIES,
    PAPER_SCENARIOS,
    REPO_ROOT,
    PaperConfig,
    PaperError,
    parse_list,
)
from sim_client.paper.figures import draw_figures
from sim_client.paper.run import run_paper
from sim_client.paper.tables import render, write_section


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


# ---------------------------------------------------------------------- the command
_DaysFlag = Annotated[int, typer.Option(min=1, help="test days per scenario (days 0..N-1)")]
_ScenariosFlag = Annotated[
    str,
    typer.Option(
        help="comma list of the paper's scenarios, or all; also baseline-disrupted (the real floor, by name only)"
    ),
]
_PoliciesFlag = Annotated[str, typer.Option(help="comma list of neuradp, myopic-ilp, hf-20/40/60, rf-20/40/60, or all")]
_JobsFlag = Annotated[int, typer.Option(min=1, help="scenario-days simulated in parallel processes")]
_DbFlag = Annotated[str | None, typer.Option(help="results database (SQLAlchemy URL); default var/dispatch.db")]
_OutFlag = Annotated[Path, typer.Option(help="Markdown file whose marked section gets the tables")]
_FiguresFlag = Annotated[Path, typer.Option(help="folder for the PNG figures")]
_SeedFlag = Annotated[int, typer.Option(help="order generator seed")]
_TimeLimitFlag = Annotated[
    float,
    typer.Option(
        min=0.001,
        help="decision time limit per epoch, seconds (ILP policies: the search gets what enumeration and "
        "scoring leave)",
    ),
]
_NoBoundFlag = Annotated[bool, typer.Option("--no-bound", help="skip the upper bound")]
_BoundDaysFlag = Annotated[
    int | None,
    typer.Option(
        min=1,
        help="compute the upper bound on test days 0..K-1 only (default: every day; a day's bound costs several "
        "seconds); gaps to it are over those days",
    ),
]
_SemanticsFlag = Annotated[str, typer.Option(help="floor rules: project (default) or authors (the authors' simulator)")]


def paper(
    days: _DaysFlag = 50,
    scenarios: _ScenariosFlag = "all",
    policies: _PoliciesFlag = "all",
    jobs: _JobsFlag = 1,
    db: _DbFlag = None,
    out: _OutFlag = Path("docs/results.md"),
    figures: _FiguresFlag = Path("docs/figures"),
    seed: _SeedFlag = 0,
    time_limit: _TimeLimitFlag = 1.0,
    no_bound: _NoBoundFlag = False,
    bound_days: _BoundDaysFlag = None,
    semantics: _SemanticsFlag = "project",
) -> None:
    """Replay every paper scenario x policy, compute the bound, write the tables and draw the figures (resumable)."""
    cfg = paper_config(
        days=days,
        scenarios=scenarios,
        policies=policies,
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
    _check_database(db)
    _note_missing_models(cfg)
    from app.version import code_version

    code = code_version()  # before this command writes its figures and tables into the tree
    try:
        res = run_paper(cfg, progress=True)
    except Exception as exc:  # an unusable --db URL, an unreadable model
        fail(f"{str(exc).splitlines()[0] if str(exc) else type(exc).__name__}")
    if res.status == "interrupted":
        err.print(f"interrupted: {len(res.simulated)} day(s) finished and kept; run the same command again to go on")
        raise typer.Exit(EXIT_INTERRUPTED)
    made = draw_figures(res, cfg.figures) if cfg.figures is not None else []
    write_section(cfg.out, render(res, made, portable_command(sys.argv[2:]), code))
    n_sim = len(res.simulated)
    err.print(
        f"{n_sim} scenario-day(s) simulated in {res.wall_s:.0f} s"
        + (f" ({res.wall_s / n_sim:.2f} s each with {cfg.jobs} job(s))" if n_sim else " (all were in the database)")
        + f"; tables written to {cfg.out}, {len(made)} figure(s) to {cfg.figures}"
    )


def paper_config(
    *, scenarios: str, policies: str, out: Path, figures: Path, semantics: str, **fields: Any
) -> PaperConfig:
    """The run's configuration of the command's flags; a flag that cannot be used is a one-line error."""
    try:
        cfg = PaperConfig(
            scenarios=parse_list(scenarios, PAPER_SCENARIOS, "scenarios", FLOOR_SCENARIOS),
            policies=parse_list(policies, PAPER_POLICIES, "policies"),
            out=out,
            figures=figures,
            semantics=semantics,
            **fields,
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
    return cfg


def _check_database(db: str | None) -> None:
    """An unusable ``--db`` is a one-line error before anything runs."""
    try:
        from app.db.results import ResultsStore

        ResultsStore(database_url_or_default(db)).list_runs(limit=1)
    except Exception as exc:  # an unusable --db URL is a user error
        fail(f"results database {db or 'default'}: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}")


def _note_missing_models(cfg: PaperConfig) -> None:
    """Say which scenarios have no NeurADP model (their cells read 'no model')."""
    missing = [s for s in cfg.scenarios if "neuradp" in cfg.policies and cfg.model(s) is None]
    if missing:
        err.print(
            f"note: no NeurADP model (models/neuradp-<scenario>.pt) for {', '.join(missing)}: their NeurADP cells "
            "read 'no model'",
            soft_wrap=True,
            highlight=False,
        )
