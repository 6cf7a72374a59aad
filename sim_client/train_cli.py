"""``sim_client train``: train a NeurADP value model offline (see docs/training.md).

``--config train.toml`` sets any field of :class:`sim_client.training.TrainConfig`; the
flags below are the common few and override the file. Seed convention: ``--seed`` picks
the order generator (arrival profile + per-epoch location weights: the warehouse's demand
pattern); day indices pick days. Training days are day indices 1,000,000 + d and the
held-out evaluation days 500,000 + k, so training never sees a test day (replays use
0..N-1). With ``--orders history.csv`` the recorded days are used instead (``--orders-days
A-B``: only the days numbered A to B): the last ``eval_days`` of them are held out for
evaluation.
"""

from __future__ import annotations

import statistics
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from app.settings import database_url_or_default, shipped_models_dir
from sim_client.console import EXIT_INTERRUPTED, fail
from sim_client.console import err as console
from sim_client.progress import sigterm_interrupts

_ScenarioNameFlag = Annotated[str, typer.Option("--scenario", help="preset name or .toml/.json file")]
_SemanticsFlag = Annotated[
    str | None,
    typer.Option(
        help="how the floor is played: project (default) or authors (the authors' simulator); overrides the scenario's"
    ),
]
_ConfigFlag = Annotated[
    Path | None, typer.Option(help="TOML file setting any training-config field (docs/training.md)")
]
_DaysFlag = Annotated[int | None, typer.Option(min=1, help="training days to simulate (config: days, default 30)")]
_SeedFlag = Annotated[int | None, typer.Option(help="order-generator seed (demand pattern) (config: seed)")]
_TrainSeedFlag = Annotated[
    int | None, typer.Option(help="seed of weights, exploration and replay sampling (config: train_seed)")
]


def default_models_dir() -> Path:
    """Where ``train`` writes a model by default: the project's ``models/`` folder (found from the package, where
    the service and ``replay`` look), or ``./models`` when the package is installed without one."""
    shipped = shipped_models_dir()
    return shipped if shipped.is_dir() else Path("models")


_OutFlag = Annotated[
    Path | None,
    typer.Option(
        help="model path (.pt + .json written); default neuradp-SCENARIO (neuradp-SCENARIO-SEMANTICS outside the "
        "project semantics) in the project's models/ folder, where the service finds it (./models when the package "
        "is installed without one)"
    ),
]
_ResumeFlag = Annotated[bool, typer.Option("--resume", help="continue from the last checkpoint of --out")]
_EvalEveryFlag = Annotated[int | None, typer.Option(min=1, help="evaluate every N training days (config: eval_every)")]
_EvalDaysFlag = Annotated[
    int | None, typer.Option(min=1, help="held-out evaluation days per evaluation (config: eval_days, default 20)")
]
_OrdersFlag = Annotated[
    Path | None,
    typer.Option(
        help="train on recorded days from this orders CSV (the replay's formats); the last eval_days are held out"
    ),
]
_OrdersDaysFlag = Annotated[
    str | None,
    typer.Option(
        help="with --orders: use only the file's days numbered A to B, e.g. 50-99 (the others are neither "
        "trained nor evaluated on)"
    ),
]
_ColumnsFlag = Annotated[str | None, typer.Option(help="map CSV columns, e.g. 'epoch=slot,minute=t,pickup_node=loc'")]
_FleetFlag = Annotated[Path | None, typer.Option(help="starting fleet per recorded day (JSON, as for replay)")]
_DbFlag = Annotated[str | None, typer.Option(help="results database (SQLAlchemy URL); default var/dispatch.db")]
_NoDbFlag = Annotated[bool, typer.Option("--no-db", help="do not record the run")]
_RayFlag = Annotated[
    bool,
    typer.Option(
        "--ray",
        help="simulate the days on Ray workers (experience collection), learn here: a local Ray runtime, or the "
        "cluster of --ray-address",
    ),
]
_RayAddressFlag = Annotated[
    str | None,
    typer.Option(help="with --ray: the cluster, e.g. ray://HEAD:10001 or auto (default: start a local runtime)"),
]
_JobsFlag = Annotated[
    int | None,
    typer.Option(
        min=1,
        help="with --ray: the number of day workers (default one per CPU of the runtime); the run is "
        "deterministic for a fixed seed and --jobs",
    ),
]


def train(
    scenario_name: _ScenarioNameFlag = "baseline",
    semantics: _SemanticsFlag = None,
    config: _ConfigFlag = None,
    days: _DaysFlag = None,
    seed: _SeedFlag = None,
    train_seed: _TrainSeedFlag = None,
    out: _OutFlag = None,
    resume: _ResumeFlag = False,
    eval_every: _EvalEveryFlag = None,
    eval_days: _EvalDaysFlag = None,
    orders: _OrdersFlag = None,
    orders_days: _OrdersDaysFlag = None,
    columns: _ColumnsFlag = None,
    fleet: _FleetFlag = None,
    db: _DbFlag = None,
    no_db: _NoDbFlag = False,
    ray: _RayFlag = False,
    ray_address: _RayAddressFlag = None,
    jobs: _JobsFlag = None,
) -> None:
    """Train a NeurADP model (Algorithm 3, docs/training.md); resumable after an interruption."""
    from app.policies.neuradp.model import scenario_model_name

    flags = {"days": days, "seed": seed, "train_seed": train_seed, "eval_every": eval_every, "eval_days": eval_days}
    sc, cfg, source = _training_inputs(scenario_name, semantics, config, flags, orders, orders_days, columns, fleet)
    if not ray and (ray_address is not None or jobs is not None):
        fail(f"{'--ray-address' if ray_address is not None else '--jobs'} needs --ray")
    path = out if out is not None else default_models_dir() / scenario_model_name(sc.name, sc.semantics.name)
    ray_started = _connect_ray(ray_address) if ray else False
    trainer = _make_trainer(source, cfg, path, ray, ray_address, jobs)
    try:
        ray_at = (ray_address or "local") if ray else None
        _run(trainer, sc, cfg, _RunRecord(db, orders, fleet, resume, ray_at), no_db)
    finally:
        if ray_started:
            from sim_client.ray_runner import shutdown

            shutdown()


def _training_inputs(
    scenario_name: str,
    semantics: str | None,
    config: Path | None,
    flags: dict[str, int | None],
    orders: Path | None,
    orders_days: str | None,
    columns: str | None,
    fleet: Path | None,
) -> tuple[Any, Any, Any]:
    """(scenario, training config, training days) of the flags; a bad input is a one-line error (exit code 2)."""
    from app.domain.layout import LayoutError
    from app.domain.params import ScenarioError
    from app.domain.params import scenario as load_scenario
    from app.domain.warehouse import Warehouse
    from sim_client.fleet import FleetError
    from sim_client.orders_io import OrdersFileError, parse_column_map
    from sim_client.training import TrainConfig, TrainingDays, load_config

    try:
        sc = load_scenario(scenario_name)
        if semantics is not None:
            sc = sc.replace(semantics=semantics)
        wh = Warehouse.from_scenario(sc)
        cfg = load_config(config) if config is not None else TrainConfig()
        cfg = cfg.replace(**{k: v for k, v in flags.items() if v is not None})
        if orders_days is not None and orders is None:
            raise ValueError("--orders-days needs --orders")
        source = TrainingDays(
            wh,
            seed=cfg.seed,
            eval_days=cfg.eval_days,
            orders_file=str(orders) if orders else None,
            columns=parse_column_map(columns),
            fleet_file=str(fleet) if fleet else None,
            day_range=parse_day_range(orders_days) if orders_days is not None else None,
        )
    except (ScenarioError, LayoutError, OrdersFileError, FleetError, ValueError, OSError) as exc:
        fail(str(exc))
    return sc, cfg, source


def _connect_ray(ray_address: str | None) -> bool:
    """Connect to Ray before anything is recorded or written (an unreachable cluster leaves nothing behind);
    True when this call started the connection."""
    try:
        from sim_client.ray_runner import RayUnavailable, connect

        return connect(ray_address)
    except (ImportError, RayUnavailable) as exc:
        fail(str(exc))


def _make_trainer(source: Any, cfg: Any, path: Path, ray: bool, ray_address: str | None, jobs: int | None) -> Any:
    """The trainer: days simulated on Ray workers (``--ray``) or here."""
    if ray:
        from sim_client.training.distributed import RayTrainer

        return RayTrainer(source.wh, cfg, path, days=source, address=ray_address, jobs=jobs)
    from sim_client.training import Trainer

    return Trainer(source.wh, cfg, path, days=source)


def parse_day_range(spec: str) -> tuple[int, int]:
    """``"50-99"`` -> ``(50, 99)`` (a ValueError naming the flag otherwise)."""
    a, sep, b = spec.partition("-")
    try:
        lo, hi = int(a), int(b)
    except ValueError:
        raise ValueError(f"--orders-days must be FIRST-LAST (day numbers, e.g. 50-99), got {spec!r}") from None
    if not sep or lo > hi or lo < 0:
        raise ValueError(f"--orders-days must be FIRST-LAST with 0 <= FIRST <= LAST, got {spec!r}")
    return lo, hi


@dataclass(frozen=True)
class _RunRecord:
    """What a training run is recorded with beside its config: where, from which inputs, how it runs."""

    db: str | None
    orders: Path | None
    fleet: Path | None
    resume: bool
    #: the Ray cluster trained on ("local": a local runtime); None without Ray
    ray: str | None


def _run(trainer: Any, sc: Any, cfg: Any, rec: _RunRecord, no_db: bool) -> None:
    """Resume or start afresh, record the run (unless ``no_db``), train with a progress bar, print the outcome."""
    _resume_or_restart(trainer, rec.resume)
    recorded = None if no_db else _start_run(trainer, sc, cfg, rec)
    store, run_id = recorded if recorded is not None else (None, None)
    state = _train_with_progress(trainer, store, run_id)
    if store is not None and run_id is not None:
        store.finish_run(run_id, "finished")
    _report(trainer, state)


def _resume_or_restart(trainer: Any, resume: bool) -> None:
    """Load the checkpoint with ``--resume`` (a bad one is a one-line error), else say one is overwritten."""
    if resume:
        try:
            resumed = trainer.load_checkpoint()
        except ValueError as exc:
            fail(str(exc))
        if resumed:
            console.print(f"resuming from {trainer.ckpt} after {trainer.state.days_done} days")
        else:
            console.print(f"no checkpoint at {trainer.ckpt}: starting afresh")
    elif trainer.ckpt.exists():
        console.print(f"[yellow]note:[/yellow] overwriting the checkpoint {trainer.ckpt} (use --resume to continue it)")


def _start_run(trainer: Any, sc: Any, cfg: Any, rec: _RunRecord) -> tuple[Any, int] | None:
    """Start the recorded training run: (store, run id), or None with a note when it cannot be recorded."""
    try:
        from app.db.results import ResultsStore
        from app.version import code_version

        store = ResultsStore(database_url_or_default(rec.db))
        run_id = store.start_run(
            kind="train",
            policy="neuradp",
            scenario_name=sc.name,
            scenario={k: v for k, v in sc.to_dict().items() if k != "description"},
            seed=cfg.seed,
            days=[],
            model_version=trainer.out.stem,
            code_version=code_version(),
            orders_source=str(rec.orders.resolve()) if rec.orders else None,  # None: generated days
            fleet_source=str(rec.fleet.resolve()) if rec.fleet else None,
            params={
                "train_config": _plain(cfg),
                "out": str(trainer.out),
                "resumed": rec.resume,
                "ray": rec.ray,
                "jobs": getattr(trainer, "jobs", None),
            },
        )
    except Exception as exc:  # noqa: BLE001 - recording is best effort; say why it is off
        console.print(f"[yellow]not recording the run:[/yellow] {str(exc).splitlines()[0]}")
        return None
    return store, run_id


def _train_with_progress(trainer: Any, store: Any, run_id: int | None) -> Any:
    """Train with a progress bar, logging each day and evaluation and recording each evaluation; Ctrl-C or
    SIGTERM marks the run interrupted and exits 130 (resume with --resume)."""
    epochs = trainer.wh.scenario.epochs
    with Progress(
        TextColumn("day {task.fields[day]}/{task.total}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("epoch {task.fields[epoch]}/" + str(epochs)),
        TextColumn("loss {task.fields[loss]}"),
        TextColumn("eval {task.fields[eval]}"),
        TimeElapsedColumn(),
        console=console,
    ) as progress:
        task = progress.add_task(
            "train",
            total=trainer.cfg.days,
            completed=trainer.state.days_done,
            day=trainer.state.days_done,
            epoch=0,
            loss="-",
            eval="-",
        )

        def on_epoch(e: int) -> None:
            progress.update(task, epoch=e + 1)

        def on_day(info: dict[str, Any]) -> None:
            loss = info["loss"]
            progress.update(task, advance=1, day=info["day"] + 1, loss="-" if loss is None else f"{loss:.4f}")
            progress.console.log(
                f"day {info['day'] + 1}: filled {info['filled']}/{info['seen']} (with exploration), "
                f"loss {'-' if loss is None else f'{loss:.4f}'}, {info['wall_s']:.0f}s"
            )

        def on_eval(rec: dict[str, Any]) -> None:
            progress.update(task, eval=f"{rec['eval_filled_mean']:.1f} (myopic {rec['myopic_mean']:.1f})")
            progress.console.log(
                f"eval after {rec['training_day']} days: {rec['eval_filled_mean']:.1f} filled vs Myopic-ILP "
                f"{rec['myopic_mean']:.1f} ({rec['points_over_myopic']:+.2f} points)"
                f"{' (best, saved)' if rec['best'] else ''}"
            )
            if store is not None and run_id is not None:
                _record_eval(store, run_id, trainer, rec)

        try:
            with sigterm_interrupts():  # a kill stops cleanly like Ctrl-C
                return trainer.train(on_day=on_day, on_epoch=on_epoch, on_eval=on_eval)
        except KeyboardInterrupt:
            if store is not None and run_id is not None:
                store.finish_run(run_id, "interrupted")
            console.print(
                f"interrupted: resume with --resume (checkpoint {trainer.ckpt}, {trainer.state.days_done} days)"
            )
            raise typer.Exit(EXIT_INTERRUPTED) from None


def _record_eval(store: Any, run_id: int, trainer: Any, rec: dict[str, Any]) -> None:
    """Store one held-out evaluation with the mean of the last 200 losses."""
    losses = trainer.state.losses[-200:]
    store.add_training_eval(
        run_id,
        training_day=rec["training_day"],
        eval_filled_mean=rec["eval_filled_mean"],
        loss=statistics.fmean(losses) if losses else None,
        extra={
            "myopic_mean": rec["myopic_mean"],
            "eval_filled": rec["eval_filled"],
            "wall_s": rec["wall_s"],
            "points_over_myopic": rec["points_over_myopic"],
        },
    )


def _report(trainer: Any, state: Any) -> None:
    """The one-line outcome: days, best and last evaluation, when Myopic-ILP was first beaten, the model."""
    last = state.history[-1] if state.history else None
    best_pts = trainer.points(state.best_eval) if state.best_eval is not None and state.myopic_eval else None
    best_txt = "" if best_pts is None else f", {best_pts:+.2f} points over Myopic-ILP"
    last_txt = "-" if last is None else f"{last['eval_filled_mean']:.1f} ({last['points_over_myopic']:+.2f} points)"
    console.print(
        f"trained {state.days_done} days in {state.wall_s:.0f}s; best eval {state.best_eval} "
        f"(day {state.best_day}{best_txt}); last eval {last_txt}; first beat Myopic-ILP at "
        f"{'-' if state.first_beat_wall_s is None else f'{state.first_beat_wall_s:.0f}s'}; model {trainer.out}"
    )


def _plain(cfg: Any) -> dict[str, Any]:
    from dataclasses import asdict

    return asdict(cfg)
