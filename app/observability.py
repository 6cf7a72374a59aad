"""Prometheus metrics and the per-epoch log line.

``EpochObserver`` is called by the service after each answered epoch has been committed (not for
replayed retries): it updates the app's own Prometheus registry and writes one log line with the
epoch's warehouse, index, policy, latency and counts (a JSON object when the logs are JSON, see
``app.logging_setup``). ``GET /metrics`` (``app.api.metrics``) renders the registry in the
Prometheus text exposition format.

Every series is labelled by ``warehouse``:

* ``dispatch_epoch_seconds{warehouse,policy}`` histogram: one epoch, from the decision's start to
  the commit of its transaction;
* ``dispatch_solve_seconds{warehouse,policy}`` histogram: the policy's own decision time;
* ``dispatch_epochs_total{warehouse,policy}``, ``dispatch_fallbacks_total{warehouse,policy}``;
* ``dispatch_decisions_total{warehouse,action}`` (assign, charge, hold);
* ``dispatch_orders_total{warehouse,outcome}``: received, assigned, rejected (left unassigned at
  their epoch), delivered_on_time, delivered_late;
* ``dispatch_orders_open{warehouse}``, ``dispatch_orders_at_risk{warehouse}``,
  ``dispatch_last_epoch{warehouse}`` gauges;
* ``dispatch_model_info{warehouse,policy,model_version}`` = 1 for the model that answers;
* ``dispatch_floor_events_total{warehouse,event}``: where the floor differed from the plan, per
  epoch: ``rerouted`` and ``delayed`` workers, orders ``picked_by_other``, ``cancelled``,
  ``cancelled_on_board``, orders of unavailable workers ``replanned_unavailable`` to others or
  ``released_unavailable``; and ``fleet_added`` / ``fleet_replaced`` / ``fleet_removed`` changes;
* ``dispatch_state_reloads_total{warehouse,kind}``, ``dispatch_state_reload_seconds_total{warehouse,kind}``:
  this replica catching up with what other replicas committed (:mod:`app.engine.sync`).
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from typing import Any

from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram
from prometheus_client.core import CounterMetricFamily, Metric
from prometheus_client.registry import Collector

from app.domain.model import EPS

log = logging.getLogger("dispatch.epoch")

EPOCH_BUCKETS = (0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0)
FLOOR_EVENTS = (
    "rerouted",
    "delayed",
    "picked_by_other",
    "cancelled",
    "cancelled_on_board",
    "replanned_unavailable",
    "released_unavailable",
)


class EpochObserver:
    """The app's metrics (its own registry, so several apps in one process do not mix) and epoch log."""

    def __init__(self, registry: CollectorRegistry | None = None) -> None:
        self.registry = registry or CollectorRegistry()
        r = self.registry
        self.epoch_seconds = Histogram(
            "dispatch_epoch_seconds",
            "Epoch latency: decision and database commit",
            ["warehouse", "policy"],
            buckets=EPOCH_BUCKETS,
            registry=r,
        )
        self.solve_seconds = Histogram(
            "dispatch_solve_seconds",
            "The policy's decision (solver) time per epoch",
            ["warehouse", "policy"],
            buckets=EPOCH_BUCKETS,
            registry=r,
        )
        self.epochs = Counter("dispatch_epochs", "Answered epochs", ["warehouse", "policy"], registry=r)
        self.fallbacks = Counter(
            "dispatch_fallbacks", "Epochs answered by the greedy fallback", ["warehouse", "policy"], registry=r
        )
        self.decisions = Counter(
            "dispatch_decisions", "Worker decisions by action", ["warehouse", "action"], registry=r
        )
        self.orders = Counter("dispatch_orders", "Orders by outcome", ["warehouse", "outcome"], registry=r)
        self.open_orders = Gauge(
            "dispatch_orders_open", "Orders assigned or picked, not delivered", ["warehouse"], registry=r
        )
        self.at_risk = Gauge(
            "dispatch_orders_at_risk",
            "Live orders whose planned drop-off is past their deadline",
            ["warehouse"],
            registry=r,
        )
        self.last_epoch = Gauge("dispatch_last_epoch", "Index of the last answered epoch", ["warehouse"], registry=r)
        self.model_info = Gauge(
            "dispatch_model_info",
            "The policy and value model answering a warehouse",
            ["warehouse", "policy", "model_version"],
            registry=r,
        )
        self.floor = Counter(
            "dispatch_floor_events",
            "Where the floor differed from the plan, and fleet changes",
            ["warehouse", "event"],
            registry=r,
        )
        self._models: dict[str, tuple[str, str]] = {}
        #: each warehouse's labelled series, looked up once (a warehouse's epochs all use the same ones)
        self._series: dict[str, _Series] = {}

    # ------------------------------------------------------------------ warehouses
    def warehouse(self, warehouse_id: str, policy: str, model_version: str | None) -> None:
        """Declare (or re-declare) the policy and model answering a warehouse."""
        key = (policy, model_version or "none")
        old = self._models.get(warehouse_id)
        if old == key:
            return
        if old is not None:
            self.model_info.remove(warehouse_id, *old)
        self.model_info.labels(warehouse_id, *key).set(1)
        self._models[warehouse_id] = key

    def forget(self, warehouse_id: str) -> None:
        """Drop every series of a deleted warehouse (a service that creates and deletes warehouses
        all day, like the embedded replay, would otherwise keep their series for ever)."""
        for metric in (
            self.epoch_seconds,
            self.solve_seconds,
            self.epochs,
            self.fallbacks,
            self.decisions,
            self.orders,
            self.open_orders,
            self.at_risk,
            self.last_epoch,
            self.model_info,
            self.floor,
        ):
            for labels in [k for k in list(metric._metrics) if k and k[0] == warehouse_id]:  # noqa: SLF001 (no public listing)
                metric.remove(*labels)
        self._models.pop(warehouse_id, None)
        self._series.pop(warehouse_id, None)

    def _series_of(self, warehouse_id: str, policy: str) -> _Series:
        """The labelled series of ``warehouse_id`` answered by ``policy`` (built on its first epoch, again when the
        policy changes)."""
        series = self._series.get(warehouse_id)
        if series is None or series.policy != policy:
            series = self._series[warehouse_id] = _Series(self, warehouse_id, policy)
        return series

    # ------------------------------------------------------------------ epochs
    def epoch(
        self,
        warehouse_id: str,
        response: dict[str, Any],
        summary: dict[str, Any],
        changed_orders: list[Any],
        open_orders: int,
        seconds: float,
    ) -> None:
        """Record one committed epoch and log its line."""
        solve = response.get("solve", {})
        policy = str(solve.get("policy"))
        self.warehouse(warehouse_id, policy, solve.get("model_version"))
        series = self._series_of(warehouse_id, policy)
        series.epoch_seconds.observe(seconds)
        series.solve_seconds.observe(float(solve.get("solve_ms", 0.0)) / 1000.0)
        series.epochs.inc()
        series.fallbacks.inc(1 if solve.get("fallback") else 0)  # the series exists from the first epoch
        actions: dict[str, int] = {"assign": 0, "charge": 0, "hold": 0}
        for d in response.get("decisions", ()):
            actions[d["action"]] = actions.get(d["action"], 0) + 1
        for action, n in actions.items():
            series.child(self.decisions, action).inc(n)
        counts = order_counts(response, summary, changed_orders)
        for outcome, n in counts.items():
            series.child(self.orders, outcome).inc(n)
        floor = summary.get("floor") or {}
        for event in FLOOR_EVENTS:
            series.child(self.floor, event).inc(int(floor.get(event, 0)))
        at_risk = len(response.get("at_risk_order_ids", ()))
        series.open_orders.set(open_orders)
        series.at_risk.set(at_risk)
        series.last_epoch.set(int(response["epoch"]))
        _log_epoch(warehouse_id, response, counts, actions, open_orders, at_risk, seconds)


class _Series:
    """One warehouse's labelled series of an :class:`EpochObserver` (``labels`` resolved once, not per epoch)."""

    def __init__(self, observer: EpochObserver, warehouse_id: str, policy: str) -> None:
        self.warehouse_id = warehouse_id
        self.policy = policy
        self.epoch_seconds = observer.epoch_seconds.labels(warehouse_id, policy)
        self.solve_seconds = observer.solve_seconds.labels(warehouse_id, policy)
        self.epochs = observer.epochs.labels(warehouse_id, policy)
        self.fallbacks = observer.fallbacks.labels(warehouse_id, policy)
        self.open_orders = observer.open_orders.labels(warehouse_id)
        self.at_risk = observer.at_risk.labels(warehouse_id)
        self.last_epoch = observer.last_epoch.labels(warehouse_id)
        self._children: dict[tuple[int, str], Any] = {}

    def child(self, metric: Any, value: str) -> Any:
        """``metric``'s series for (this warehouse, ``value``)."""
        key = (id(metric), value)
        out = self._children.get(key)
        if out is None:
            out = self._children[key] = metric.labels(self.warehouse_id, value)
        return out


def order_counts(response: dict[str, Any], summary: dict[str, Any], changed_orders: list[Any]) -> dict[str, int]:
    """An epoch's orders by outcome: received, assigned, rejected, delivered on time and late."""
    on_time = late = 0
    for rec in changed_orders:
        if rec.status == "delivered" and rec.delivered_at is not None:
            if rec.delivered_at <= rec.order.deadline + EPS:
                on_time += 1
            else:
                late += 1
    return {
        "received": int(summary.get("new_orders", 0)),
        "assigned": int(summary.get("assigned_orders", 0)),
        "rejected": len(response.get("unassigned_order_ids", ())),
        "delivered_on_time": on_time,
        "delivered_late": late,
    }


def _log_epoch(
    warehouse_id: str,
    response: dict[str, Any],
    counts: dict[str, int],
    actions: dict[str, int],
    open_orders: int,
    at_risk: int,
    seconds: float,
) -> None:
    """The epoch's log line (its fields as ``extra`` for the JSON log)."""
    solve = response.get("solve", {})
    policy = str(solve.get("policy"))
    fallback = bool(solve.get("fallback"))
    log.info(
        "epoch %s of %s: %s in %.1f ms, %d new, %d assigned, %d rejected, %d delivered%s",
        response["epoch"],
        warehouse_id,
        policy,
        seconds * 1000.0,
        counts["received"],
        counts["assigned"],
        counts["rejected"],
        counts["delivered_on_time"] + counts["delivered_late"],
        " (fallback)" if fallback else "",
        extra={
            "event": "epoch",
            "warehouse": warehouse_id,
            "epoch": int(response["epoch"]),
            "time": response.get("time"),
            "policy": policy,
            "model_version": solve.get("model_version"),
            "ms": round(seconds * 1000.0, 3),
            "solve_ms": round(float(solve.get("solve_ms", 0.0)), 3),
            "fallback": fallback,
            "orders": counts,
            "decisions": actions,
            "open_orders": open_orders,
            "at_risk": at_risk,
        },
    )


def fleet_hook(observer: EpochObserver):  # type: ignore[no-untyped-def]
    """The service's fleet hook feeding ``observer`` (warehouse id, the change's event)."""

    def hook(warehouse_id: str, event: dict[str, Any]) -> None:
        observer.floor.labels(warehouse_id, f"fleet_{event['action']}").inc()
        log.info(
            "fleet change %s of %s: %s %s",
            event.get("seq"),
            warehouse_id,
            event["action"],
            event["worker_id"],
            extra={
                "event": "fleet",
                "warehouse": warehouse_id,
                **{k: event.get(k) for k in ("seq", "action", "worker_id", "after_epoch")},
            },
        )

    return hook


class ReloadCollector(Collector):
    """``dispatch_state_reloads_total`` and ``dispatch_state_reload_seconds_total`` from a service's
    :class:`app.engine.sync.ReloadStats`, read at each scrape."""

    def __init__(self, stats: Any) -> None:
        self.stats = stats

    def collect(self) -> Iterator[Metric]:
        count = CounterMetricFamily(
            "dispatch_state_reloads", "Catch-ups with state other replicas committed", labels=["warehouse", "kind"]
        )
        seconds = CounterMetricFamily(
            "dispatch_state_reload_seconds", "Seconds spent catching up", labels=["warehouse", "kind"]
        )
        for warehouse, kind, n, s in self.stats.snapshot():
            count.add_metric([warehouse, kind], n)
            seconds.add_metric([warehouse, kind], s)
        yield count
        yield seconds


def epoch_hook(observer: EpochObserver):  # type: ignore[no-untyped-def]
    """The service's epoch hook feeding ``observer`` (engine, step result, seconds)."""

    def hook(eng: Any, result: Any, seconds: float) -> None:
        observer.epoch(
            eng.config.id, result.response, result.summary, result.changed_orders, result.open_orders, seconds
        )

    return hook
