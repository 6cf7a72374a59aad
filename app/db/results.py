"""The results repository: replay and training runs and their per-day metrics.

Every write is validated and commits in its own transaction, so a replay that dies keeps
the days it finished (its run stays ``running``; ``finish_run`` marks how it ended).

Summaries (:func:`summarize`) follow the paper's table: orders seen (mean), filled mean ±
sample standard deviation, filled as % of seen, mean delivery time and mean AGV battery (means of the per-day
means, as ``sim_client replay`` prints them); :func:`percent_increase` is the paper's
"% increase".
"""

from __future__ import annotations

import math
import numbers
import statistics
from collections.abc import Mapping, Sequence
from datetime import UTC, datetime
from typing import Any

from sqlalchemy import select
from sqlalchemy.exc import IntegrityError

from app.db.base import utcnow
from app.db.models import FINAL_STATUSES, RUN_KINDS, Run, RunDay, TrainingEval
from app.db.session import make_engine, session_factory

REQUIRED_DAY_KEYS = ("day", "seen", "filled", "accepted", "mean_delivery_minutes", "mean_agv_battery")


class RunNotFound(KeyError):
    """No run with this id in the results database."""

    def __init__(self, run_id: int) -> None:
        super().__init__(run_id)
        self.run_id = run_id

    def __str__(self) -> str:
        return f"no run with id {self.run_id}"


class RunStateError(ValueError):
    """The run is not in a state that allows this write (e.g. adding a day to a finished run)."""


# --- validation helpers -------------------------------------------------------------------


def _jsonable(value: Any, where: str) -> Any:
    """A JSON-safe copy: numpy scalars become Python numbers, tuples lists, NaN/inf None."""
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, numbers.Integral):
        return int(value)
    if isinstance(value, numbers.Real):
        f = float(value)
        return f if math.isfinite(f) else None
    if isinstance(value, Mapping):
        out: dict[str, Any] = {}
        for k, v in value.items():
            if isinstance(k, bool) or not isinstance(k, (str, int)):
                raise ValueError(f"{where}: key {k!r} is not a string")
            out[str(k)] = _jsonable(v, f"{where}.{k}")
        return out
    if isinstance(value, (list, tuple)):
        return [_jsonable(v, f"{where}[{i}]") for i, v in enumerate(value)]
    item = getattr(value, "item", None)  # 0-d numpy arrays and similar
    if callable(item):
        try:
            return _jsonable(item(), where)
        except (TypeError, ValueError):
            pass
    raise ValueError(f"{where}: {type(value).__name__} value {value!r} is not JSON-serialisable")


def _text(value: Any, name: str, *, optional: bool = False, max_len: int = 1024) -> str | None:
    if value is None and optional:
        return None
    if not isinstance(value, str) or not value.strip():
        raise ValueError(f"{name} must be a non-empty string, got {value!r}")
    if len(value) > max_len:
        raise ValueError(f"{name} is longer than {max_len} characters")
    return value


def _int(value: Any, name: str, *, minimum: int | None = 0) -> int:
    if isinstance(value, bool):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    integral = isinstance(value, numbers.Integral)
    if not (integral or (isinstance(value, numbers.Real) and float(value).is_integer())):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    out = int(value)
    if minimum is not None and out < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {out}")
    return out


def _float(value: Any, name: str, *, minimum: float | None = None) -> float | None:
    """A finite float, or None for None/NaN/inf (a metric with nothing to average)."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a number or None, got {value!r}")
    out = float(value)
    if not math.isfinite(out):
        return None
    if minimum is not None and out < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {out}")
    return out


def _dict(value: Any, name: str) -> dict[str, Any]:
    if not isinstance(value, Mapping):
        raise ValueError(f"{name} must be a dict, got {type(value).__name__}")
    return _jsonable(value, name)


def _iso(dt: datetime | None) -> str | None:
    if dt is None:
        return None
    if dt.tzinfo is None:  # SQLite hands back naive datetimes; they were written in UTC
        dt = dt.replace(tzinfo=UTC)
    return dt.isoformat()


# --- summaries ----------------------------------------------------------------------------


def summarize(days: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """The paper's figures over a run's day results (dicts with seen, filled, ...).

    Returns days, seen_mean, filled_mean, filled_stdev (sample; 0.0 for one day),
    filled_pct_of_seen, accepted_mean, mean_delivery_minutes and mean_agv_battery (means
    of the days' values, days without a value left out); the means are None without days.
    """
    n = len(days)
    if n == 0:
        return {
            "days": 0,
            "seen_mean": None,
            "filled_mean": None,
            "filled_stdev": None,
            "filled_pct_of_seen": None,
            "accepted_mean": None,
            "mean_delivery_minutes": None,
            "mean_agv_battery": None,
        }
    seen = [float(d["seen"]) for d in days]
    filled = [float(d["filled"]) for d in days]
    accepted = [float(d["accepted"]) for d in days]
    seen_mean = statistics.fmean(seen)
    filled_mean = statistics.fmean(filled)
    deliveries = [d["mean_delivery_minutes"] for d in days if d.get("mean_delivery_minutes") is not None]
    batteries = [d["mean_agv_battery"] for d in days if d.get("mean_agv_battery") is not None]
    return {
        "days": n,
        "seen_mean": seen_mean,
        "filled_mean": filled_mean,
        "filled_stdev": statistics.stdev(filled) if n > 1 else 0.0,
        "filled_pct_of_seen": 100.0 * filled_mean / seen_mean if seen_mean > 0 else None,
        "accepted_mean": statistics.fmean(accepted),
        "mean_delivery_minutes": statistics.fmean(deliveries) if deliveries else None,
        "mean_agv_battery": statistics.fmean(batteries) if batteries else None,
    }


def percent_increase(summary: Mapping[str, Any], baseline: Mapping[str, Any]) -> float | None:
    """The paper's "% increase" of ``summary`` over ``baseline``: (filled A − filled B) / seen × 100.

    ``seen`` is the mean of both runs' mean orders seen (the same figure when they replay the
    same days), as in ``sim_client.replay.pct_increase``.
    """
    a, b = summary.get("filled_mean"), baseline.get("filled_mean")
    seen_a, seen_b = summary.get("seen_mean"), baseline.get("seen_mean")
    if a is None or b is None or seen_a is None or seen_b is None:
        return None
    seen = (seen_a + seen_b) / 2
    return 100.0 * (a - b) / seen if seen > 0 else None


# --- the store ----------------------------------------------------------------------------


def _day_dict(row: RunDay) -> dict[str, Any]:
    return {
        "day": row.day,
        "seen": row.seen,
        "filled": row.filled,
        "accepted": row.accepted,
        "mean_delivery_minutes": row.mean_delivery_minutes,
        "mean_agv_battery": row.mean_agv_battery,
        "metrics": row.metrics,
        "recorded_at": _iso(row.recorded_at),
    }


def _eval_dict(row: TrainingEval) -> dict[str, Any]:
    return {
        "training_day": row.training_day,
        "eval_filled_mean": row.eval_filled_mean,
        "loss": row.loss,
        "extra": row.extra,
        "created_at": _iso(row.created_at),
    }


def _run_dict(run: Run, days: list[dict[str, Any]]) -> dict[str, Any]:
    return {
        "id": run.id,
        "kind": run.kind,
        "policy": run.policy,
        "scenario_name": run.scenario_name,
        "scenario": run.scenario,
        "seed": run.seed,
        "days": list(run.days),
        "days_done": len(days),
        "model_version": run.model_version,
        "code_version": run.code_version,
        "orders_source": run.orders_source,
        "fleet_source": run.fleet_source,
        "params": run.params,
        "status": run.status,
        "started_at": _iso(run.started_at),
        "finished_at": _iso(run.finished_at),
        "summary": summarize(days),
    }


class ResultsStore:
    """Runs and day results in the database at ``url`` (callers without one pass
    ``app.settings.database_url_or_default(None)``)."""

    def __init__(self, url: str) -> None:
        self.url = url
        self._engine = make_engine(self.url)
        self._sessions = session_factory(self._engine)

    # writes ------------------------------------------------------------------------------

    def start_run(
        self,
        *,
        kind: str,
        policy: str,
        scenario_name: str,
        scenario: dict,
        seed: int | None,
        days: list[int],
        model_version: str | None,
        code_version: str,
        orders_source: str | None,
        fleet_source: str | None,
        params: dict,
    ) -> int:
        """Record a new run (status ``running``) and return its id."""
        if kind not in RUN_KINDS:
            raise ValueError(f"kind must be one of {', '.join(RUN_KINDS)}, got {kind!r}")
        if not isinstance(days, (list, tuple)):
            raise ValueError(f"days must be a list of day numbers, got {type(days).__name__}")
        day_list = [_int(d, f"days[{i}]") for i, d in enumerate(days)]
        if len(set(day_list)) != len(day_list):
            raise ValueError("days must not repeat a day")
        run = Run(
            kind=kind,
            policy=_text(policy, "policy", max_len=128),
            scenario_name=_text(scenario_name, "scenario_name", max_len=128),
            scenario=_dict(scenario, "scenario"),
            seed=None if seed is None else _int(seed, "seed", minimum=None),
            days=day_list,
            model_version=_text(model_version, "model_version", optional=True, max_len=256),
            code_version=_text(code_version, "code_version", max_len=128),
            orders_source=_text(orders_source, "orders_source", optional=True),
            fleet_source=_text(fleet_source, "fleet_source", optional=True),
            params=_dict(params, "params"),
            status="running",
            started_at=utcnow(),
        )
        with self._sessions.begin() as session:
            session.add(run)
            session.flush()
            return run.id

    def add_day(self, run_id: int, result: dict) -> None:
        """Record one finished day of a running run, in its own transaction."""
        if not isinstance(result, Mapping):
            raise ValueError(f"result must be a dict of metrics, got {type(result).__name__}")
        missing = [k for k in REQUIRED_DAY_KEYS if k not in result]
        if missing:
            raise ValueError(f"day result lacks {', '.join(missing)}")
        day = _int(result["day"], "day")
        seen = _int(result["seen"], "seen")
        filled = _int(result["filled"], "filled")
        accepted = _int(result["accepted"], "accepted")
        if filled > seen:
            raise ValueError(f"day {day}: filled ({filled}) exceeds seen ({seen})")
        if accepted > seen:
            raise ValueError(f"day {day}: accepted ({accepted}) exceeds seen ({seen})")
        row = RunDay(
            day=day,
            seen=seen,
            filled=filled,
            accepted=accepted,
            mean_delivery_minutes=_float(result["mean_delivery_minutes"], "mean_delivery_minutes", minimum=0.0),
            mean_agv_battery=_float(result["mean_agv_battery"], "mean_agv_battery"),
            metrics=_dict(result, "result"),
            recorded_at=utcnow(),
        )
        try:
            with self._sessions.begin() as session:
                run = self._running(session, run_id, "add a day to")
                if run.kind == "replay" and day not in run.days:
                    raise ValueError(f"day {day} is not one of run {run_id}'s days")
                exists = session.scalar(select(RunDay.id).where(RunDay.run_id == run.id, RunDay.day == day))
                if exists is not None:
                    raise ValueError(f"run {run_id} already has a result for day {day}")
                row.run_id = run.id
                session.add(row)
        except IntegrityError as exc:  # a concurrent writer recorded the same day
            raise ValueError(f"run {run_id} already has a result for day {day}") from exc

    def finish_run(self, run_id: int, status: str = "finished") -> None:
        """Mark a running run as finished, interrupted or failed (again with the same status: no-op)."""
        if status not in FINAL_STATUSES:
            raise ValueError(f"status must be one of {', '.join(FINAL_STATUSES)}, got {status!r}")
        with self._sessions.begin() as session:
            run = self._get(session, run_id)
            if run.status == status:
                return
            if run.status != "running":
                raise RunStateError(f"run {run_id} is already {run.status}; cannot mark it {status}")
            run.status = status
            run.finished_at = utcnow()

    def add_training_eval(
        self,
        run_id: int,
        *,
        training_day: int,
        eval_filled_mean: float | None,
        loss: float | None,
        extra: dict | None = None,
    ) -> None:
        """Record an evaluation of a running training run's model after ``training_day`` days."""
        row = TrainingEval(
            training_day=_int(training_day, "training_day"),
            eval_filled_mean=_float(eval_filled_mean, "eval_filled_mean", minimum=0.0),
            loss=_float(loss, "loss"),
            extra={} if extra is None else _dict(extra, "extra"),
            created_at=utcnow(),
        )
        with self._sessions.begin() as session:
            run = self._running(session, run_id, "add a training evaluation to")
            if run.kind != "train":
                raise ValueError(f"run {run_id} is a {run.kind} run, not a training run")
            row.run_id = run.id
            session.add(row)

    # reads -------------------------------------------------------------------------------

    def list_runs(self, *, limit: int = 50, kind: str | None = None) -> list[dict]:
        """The latest runs first (at most ``limit``), each with its summary but without day rows."""
        limit = _int(limit, "limit", minimum=1)
        if kind is not None and kind not in RUN_KINDS:
            raise ValueError(f"kind must be one of {', '.join(RUN_KINDS)}, got {kind!r}")
        with self._sessions() as session:
            query = select(Run).order_by(Run.id.desc()).limit(limit)
            if kind is not None:
                query = query.where(Run.kind == kind)
            runs = list(session.scalars(query))
            by_run: dict[int, list[dict[str, Any]]] = {run.id: [] for run in runs}
            if runs:
                rows = session.scalars(
                    select(RunDay).where(RunDay.run_id.in_(by_run)).order_by(RunDay.run_id, RunDay.day)
                )
                for row in rows:
                    by_run[row.run_id].append(_day_dict(row))
            return [_run_dict(run, by_run[run.id]) for run in runs]

    def get_run(self, run_id: int) -> dict | None:
        """The run with its day results (sorted by day) and training evaluations, or None."""
        with self._sessions() as session:
            run = session.get(Run, self._id(run_id))
            if run is None:
                return None
            days = [_day_dict(row) for row in run.day_results]
            out = _run_dict(run, days)
            out["day_results"] = days
            out["training_evals"] = [_eval_dict(row) for row in run.training_evals]
            return out

    # internals ---------------------------------------------------------------------------

    @staticmethod
    def _id(run_id: Any) -> int:
        return _int(run_id, "run_id", minimum=None)

    def _get(self, session: Any, run_id: Any) -> Run:
        run = session.get(Run, self._id(run_id), with_for_update=False)
        if run is None:
            raise RunNotFound(self._id(run_id))
        return run

    def _running(self, session: Any, run_id: Any, action: str) -> Run:
        run = self._get(session, run_id)
        if run.status != "running":
            raise RunStateError(f"cannot {action} run {run_id}: it is {run.status}")
        return run
