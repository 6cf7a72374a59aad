"""Order days to and from CSV.

The project's format: ``day, epoch, minute, order_id, pickup_node, human_only, deadline``.
Reading also recognises common WMS-export names (``epoch_index``, ``arrival_minute``,
``node``, ``location``, ``id``, ...) and takes an explicit mapping of other names
(``--columns epoch=slot,minute=t``). ``deadline`` may be absent: arrival + max delay.
Errors name the file, line and column.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path

from app.domain.model import Order
from app.domain.params import Scenario
from app.domain.warehouse import Warehouse

COLUMNS = ("day", "epoch", "minute", "order_id", "pickup_node", "human_only", "deadline")
ALIASES: dict[str, tuple[str, ...]] = {
    "day": ("day", "day_index", "date"),
    "epoch": ("epoch", "epoch_index", "period", "slot"),
    "minute": ("minute", "arrival_minute", "arrival", "time", "arrival_time"),
    "order_id": ("order_id", "id", "order", "orderid"),
    "pickup_node": ("pickup_node", "node", "pickup", "location", "pickup_location"),
    "human_only": ("human_only", "humanonly", "human"),
    "deadline": ("deadline", "due", "due_minute"),
}
REQUIRED = ("day", "order_id", "pickup_node")


class OrdersFileError(ValueError):
    """An orders CSV that cannot be used."""


def parse_column_map(spec: str | None) -> dict[str, str]:
    """``"epoch=slot,minute=t"`` -> ``{"epoch": "slot", "minute": "t"}``."""
    if not spec:
        return {}
    out: dict[str, str] = {}
    for part in spec.split(","):
        if "=" not in part:
            raise OrdersFileError(f"column mapping {part!r}: expected FIELD=COLUMN")
        k, v = (x.strip() for x in part.split("=", 1))
        if k not in COLUMNS:
            raise OrdersFileError(f"column mapping: unknown field {k!r} (fields: {', '.join(COLUMNS)})")
        out[k] = v
    return out


def write_orders(path: str | Path, days: Iterable[tuple[int, list[list[Order]]]], epoch_minutes: float) -> int:
    """Write days (``(day, epochs)`` pairs) in the project's format; returns the row count."""
    rows = 0
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(COLUMNS)
        for day, epochs in days:
            for e, orders in enumerate(epochs):
                for o in orders:
                    w.writerow([day, e, _num(o.arrival), o.id, o.node, int(o.human_only), _num(o.deadline)])
                    rows += 1
    return rows


def _num(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else repr(float(x))


def _bool(raw: str) -> bool:
    v = raw.strip().lower()
    if v in ("1", "true", "yes", "y", "t"):
        return True
    if v in ("0", "false", "no", "n", "f", ""):
        return False
    raise ValueError(f"not a boolean: {raw!r}")


def read_orders(
    path: str | Path, wh: Warehouse, columns: Mapping[str, str] | None = None
) -> dict[int, list[list[Order]]]:
    """Read an orders CSV into ``{day: [orders of epoch 0, epoch 1, ...]}``."""
    p = Path(path)
    try:
        fh = open(p, newline="")  # noqa: SIM115 - closed by the with-block below, after the error mapping
    except OSError as exc:
        raise OrdersFileError(f"orders file {p}: cannot be read ({exc.strerror})") from None
    with fh:
        reader = csv.reader(fh)
        try:
            header = [h.strip() for h in next(reader)]
        except StopIteration:
            raise OrdersFileError(f"orders file {p}: it is empty") from None
        except (csv.Error, UnicodeDecodeError) as exc:
            raise OrdersFileError(f"orders file {p}: not a CSV file ({exc})") from None
        idx = _column_index(p, header, columns)
        days = _read_rows(p, reader, header, idx, wh)
    if not days:
        raise OrdersFileError(f"orders file {p}: no orders")
    return days


def _column_index(p: Path, header: list[str], columns: Mapping[str, str] | None) -> dict[str, int]:
    """Field -> column index: the mapped name where ``columns`` gives one, else the first alias in the header."""
    lower = {h.lower(): i for i, h in enumerate(header)}
    idx: dict[str, int] = {}
    for field in COLUMNS:
        if columns and field in columns:
            name = columns[field]
            if name.lower() not in lower:
                raise OrdersFileError(f"orders file {p}: mapped column {name!r} (for {field}) is missing")
            idx[field] = lower[name.lower()]
            continue
        alias = next((a for a in ALIASES[field] if a in lower), None)
        if alias is not None:
            idx[field] = lower[alias]
    missing = [f for f in REQUIRED if f not in idx]
    if "epoch" not in idx and "minute" not in idx:
        missing.append("epoch or minute")
    if missing:
        raise OrdersFileError(f"orders file {p}: missing column(s) {', '.join(missing)} (header: {', '.join(header)})")
    return idx


def _read_rows(
    p: Path, reader: Iterator[list[str]], header: list[str], idx: dict[str, int], wh: Warehouse
) -> dict[int, list[list[Order]]]:
    """The orders of every data row, by day and epoch; an order id repeated within a day is refused."""
    sc = wh.scenario
    days: dict[int, list[list[Order]]] = {}
    seen: dict[int, set[str]] = {}
    line = 1
    try:
        for line, row in enumerate(reader, start=2):
            if not row or all(not c.strip() for c in row):
                continue
            if len(row) < len(header):
                raise OrdersFileError(f"orders file {p}, line {line}: {len(row)} fields, header has {len(header)}")
            day, epoch, order = _row_order(row, idx, wh, f"orders file {p}, line {line}")
            ids = seen.setdefault(day, set())
            if order.id in ids:
                raise OrdersFileError(f"orders file {p}, line {line}: order id {order.id!r} repeats on day {day}")
            ids.add(order.id)
            epochs = days.get(day)
            if epochs is None:
                epochs = days[day] = [[] for _ in range(sc.epochs)]
            epochs[epoch].append(order)
    except csv.Error as exc:
        raise OrdersFileError(f"orders file {p}, line {line}: {exc}") from None
    except UnicodeDecodeError:
        raise OrdersFileError(f"orders file {p}, line {line}: not UTF-8 text") from None
    return days


def _row_order(row: list[str], idx: dict[str, int], wh: Warehouse, where: str) -> tuple[int, int, Order]:
    """One data row as (day, epoch, order); a bad value raises naming ``where`` and the column."""
    sc = wh.scenario
    col = "day"
    try:
        day = _count(row[idx["day"]])
        col = "minute"
        minute = _minute(row[idx["minute"]]) if "minute" in idx else None
        col = "epoch"
        epoch, minute = _epoch(row[idx["epoch"]] if "epoch" in idx else None, minute, sc)
        col = "pickup_node"
        node = int(row[idx["pickup_node"]])
        if not 0 <= node < wh.layout.n:
            raise ValueError(f"unknown node (the layout has nodes 0..{wh.layout.n - 1})")
        col = "human_only"
        human = _bool(row[idx["human_only"]]) if "human_only" in idx else False
        col = "deadline"
        deadline = _deadline(row[idx["deadline"]] if "deadline" in idx else "", minute, sc)
        col = "order_id"
        oid = row[idx["order_id"]].strip()
        if not oid:
            raise ValueError("empty")
    except ValueError as exc:
        raise OrdersFileError(f"{where}, column {col}: bad value ({exc})") from None
    return day, epoch, Order(oid, node, minute, deadline, human)


def _count(raw: str) -> int:
    """A day or epoch index: an integer >= 0."""
    n = int(raw)
    if n < 0:
        raise ValueError("negative")
    return n


def _minute(raw: str) -> float:
    minute = float(raw)
    if not math.isfinite(minute) or minute < 0:
        raise ValueError("negative or not finite")
    return minute


def _epoch(raw: str | None, minute: float | None, sc: Scenario) -> tuple[int, float]:
    """(epoch, arrival minute) from the epoch column, the minute column or both (which must agree)."""
    if raw is not None:
        epoch = _count(raw)
        if minute is None:
            minute = epoch * sc.epoch_minutes
        elif not epoch * sc.epoch_minutes <= minute < (epoch + 1) * sc.epoch_minutes:
            raise ValueError(
                f"epoch {epoch} covers minutes {epoch * sc.epoch_minutes:g}-"
                f"{(epoch + 1) * sc.epoch_minutes:g}, the minute column says {minute:g}"
            )
    else:
        assert minute is not None  # the header has an epoch or a minute column
        epoch = int(minute // sc.epoch_minutes)
    if not 0 <= epoch < sc.epochs:
        raise ValueError(f"outside the day's {sc.epochs} epochs")
    return epoch, minute


def _deadline(raw: str, minute: float, sc: Scenario) -> float:
    """The deadline column's value, or arrival + the scenario's largest delay where it is absent or empty."""
    if not raw.strip():
        return minute + sc.max_delay
    deadline = float(raw)
    if not math.isfinite(deadline) or deadline < minute:
        raise ValueError("before the arrival minute")
    return deadline
