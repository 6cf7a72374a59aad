"""Tables of replay and training runs: one ``Run`` per invocation, one ``RunDay`` per simulated day."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import JSON, CheckConstraint, Float, ForeignKey, Integer, String, UniqueConstraint
from sqlalchemy.orm import Mapped, mapped_column, relationship

from app.db.base import Base, UTCDateTime, utcnow

RUN_KINDS = ("replay", "train")
RUN_STATUSES = ("running", "finished", "interrupted", "failed")
FINAL_STATUSES = ("finished", "interrupted", "failed")


def _in(column: str, values: tuple[str, ...]) -> str:
    return f"{column} IN ({', '.join(repr(v) for v in values)})"


class Run(Base):
    """One replay or training invocation: what ran (policy, scenario, seeds, versions) and when."""

    __tablename__ = "runs"
    __table_args__ = (
        CheckConstraint(_in("kind", RUN_KINDS), name="kind"),
        CheckConstraint(_in("status", RUN_STATUSES), name="status"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    kind: Mapped[str] = mapped_column(String(16))
    policy: Mapped[str] = mapped_column(String(128), index=True)
    scenario_name: Mapped[str] = mapped_column(String(128))
    scenario: Mapped[dict[str, Any]] = mapped_column(JSON)
    seed: Mapped[int | None] = mapped_column(Integer)
    days: Mapped[list[int]] = mapped_column(JSON)
    model_version: Mapped[str | None] = mapped_column(String(256))
    code_version: Mapped[str] = mapped_column(String(128))
    orders_source: Mapped[str | None] = mapped_column(String(1024))
    fleet_source: Mapped[str | None] = mapped_column(String(1024))
    params: Mapped[dict[str, Any]] = mapped_column(JSON)
    status: Mapped[str] = mapped_column(String(16), default="running")
    started_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)
    finished_at: Mapped[datetime | None] = mapped_column(UTCDateTime())

    day_results: Mapped[list[RunDay]] = relationship(
        back_populates="run", cascade="all, delete-orphan", passive_deletes=True, order_by="RunDay.day"
    )
    training_evals: Mapped[list[TrainingEval]] = relationship(
        back_populates="run", cascade="all, delete-orphan", passive_deletes=True, order_by="TrainingEval.id"
    )


class RunDay(Base):
    """One table row of a run's day: the metrics of one simulated day of a run (all of them in ``metrics``, the
    headline ones as columns)."""

    __tablename__ = "day_results"
    __table_args__ = (UniqueConstraint("run_id", "day"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"))  # indexed by the unique key
    day: Mapped[int] = mapped_column(Integer)
    seen: Mapped[int] = mapped_column(Integer)
    filled: Mapped[int] = mapped_column(Integer)
    accepted: Mapped[int] = mapped_column(Integer)
    mean_delivery_minutes: Mapped[float | None] = mapped_column(Float)
    mean_agv_battery: Mapped[float | None] = mapped_column(Float)
    metrics: Mapped[dict[str, Any]] = mapped_column(JSON)
    recorded_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)

    run: Mapped[Run] = relationship(back_populates="day_results")


class TrainingEval(Base):
    """One evaluation of a training run's value model after ``training_day`` days of training."""

    __tablename__ = "training_evals"

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"), index=True)
    training_day: Mapped[int] = mapped_column(Integer)
    eval_filled_mean: Mapped[float | None] = mapped_column(Float)
    loss: Mapped[float | None] = mapped_column(Float)
    extra: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)

    run: Mapped[Run] = relationship(back_populates="training_evals")
