"""Plain value types of the domain: orders, workers, actions."""

from __future__ import annotations

from dataclasses import dataclass, fields
from enum import StrEnum

#: times below this (minutes) count as zero: a worker this close to its next node stands on it
EPS = 1e-9


class WorkerKind(StrEnum):
    HUMAN = "human"
    AGV = "agv"


class WorkerStatus(StrEnum):
    """Whether a worker can be planned for: ``available``, on a ``break``, or ``offline`` (down, out of service).

    A worker that is not available stands still (it does not move, and an AGV's battery does not
    change), gets no new order and no charge mission; what it carries stays with it."""

    AVAILABLE = "available"
    BREAK = "break"
    OFFLINE = "offline"


@dataclass(frozen=True, slots=True)
class Order:
    """An order: where it is picked, when it arrived, its drop-off deadline (minutes)."""

    id: str
    node: int
    arrival: float
    deadline: float
    human_only: bool = False


@dataclass(frozen=True, slots=True)
class Worker:
    """One worker's state at an instant.

    The worker stands at ``node``; when ``to_next > 0`` it is travelling on the edge
    ``node -> next_node`` and reaches ``next_node`` in ``to_next`` minutes (it cannot turn
    back). ``pending`` are the orders still to pick, in visiting order; ``onboard`` the
    orders carried. ``charging`` marks an AGV on a charge mission (heading to or at the
    charger) that has no orders. ``status``: see :class:`WorkerStatus` (only an available
    worker moves or is given orders).
    """

    id: str
    kind: WorkerKind
    capacity: int
    node: int
    battery: float = 100.0
    next_node: int = -1
    to_next: float = 0.0
    pending: tuple[Order, ...] = ()
    onboard: tuple[Order, ...] = ()
    charging: bool = False
    status: WorkerStatus = WorkerStatus.AVAILABLE

    @property
    def available(self) -> bool:
        return self.status is WorkerStatus.AVAILABLE

    @property
    def can_charge(self) -> bool:
        """Whether a charge mission is an action for this worker now (an available, idle AGV)."""
        return (
            self.kind is WorkerKind.AGV
            and not self.pending
            and not self.onboard
            and self.status is WorkerStatus.AVAILABLE
        )

    @property
    def is_agv(self) -> bool:
        return self.kind is WorkerKind.AGV

    @property
    def load(self) -> int:
        return len(self.pending) + len(self.onboard)

    @property
    def free(self) -> int:
        return self.capacity - self.load

    @property
    def idle(self) -> bool:
        return not self.pending and not self.onboard

    @property
    def start(self) -> tuple[int, float]:
        """The node a new route starts from and the minutes until the worker stands there."""
        if self.to_next > EPS:
            return self.next_node, self.to_next
        return self.node, 0.0

    def with_(self, **changes: object) -> Worker:
        """A copy with ``changes`` (what ``dataclasses.replace`` gives, without its per-call overhead:
        the movement and the service's engine copy workers every epoch)."""
        new = object.__new__(Worker)
        for f in _WORKER_FIELD_NAMES:
            _set(new, f, getattr(self, f))
        for k, v in changes.items():
            if k not in _WORKER_FIELDS:
                raise TypeError(f"Worker has no field {k!r}")
            _set(new, k, v)
        return new


_set = object.__setattr__
_WORKER_FIELDS = frozenset(f.name for f in fields(Worker))
_WORKER_FIELD_NAMES = tuple(f.name for f in fields(Worker))


class ActionKind(StrEnum):
    ASSIGN = "assign"
    CHARGE = "charge"
    HOLD = "hold"


@dataclass(frozen=True, slots=True)
class Batch:
    """New orders for a worker and the full pick-up route that serves them.

    ``route`` holds every pending order (old and new) in visiting order;
    ``route_minutes`` is the time from now until the drop-off at the end of it.
    """

    orders: tuple[Order, ...]
    route: tuple[Order, ...]
    route_minutes: float

    @property
    def size(self) -> int:
        return len(self.orders)


@dataclass(frozen=True, slots=True)
class Action:
    kind: ActionKind
    batch: Batch | None = None

    @property
    def orders(self) -> tuple[Order, ...]:
        return self.batch.orders if self.batch is not None else ()


HOLD = Action(ActionKind.HOLD)
CHARGE = Action(ActionKind.CHARGE)
