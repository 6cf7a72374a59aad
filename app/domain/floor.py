"""What the floor reports that changes a plan: workers that stop being available, cancelled orders.

One implementation for the service's engine and the simulator's floor (so a policy called
directly and the service see the same epoch):

* :func:`release_unavailable`: a worker on a break or offline keeps what it carries, and its
  unpicked orders leave its route, to be offered again in the same epoch (re-planned to other
  workers, or released);
* :func:`cancel_orders`: a cancelled order that is still to pick leaves the route of the worker
  that has it; one already on board stays there (the worker carries it to the drop-off, where
  it is taken back) and is named, so it is no longer counted as filled.
"""

from __future__ import annotations

from collections.abc import Collection, Sequence
from dataclasses import dataclass

from app.domain.model import Order, Worker


def release_unavailable(workers: Sequence[Worker]) -> tuple[tuple[Worker, ...], tuple[Order, ...]]:
    """The workers with the unpicked orders of every unavailable worker taken off its route, and those orders.

    The released orders come in worker order, each worker's in its route order; an available
    worker is returned unchanged."""
    out: list[Worker] = []
    released: list[Order] = []
    for w in workers:
        if not w.available and w.pending:
            released.extend(w.pending)
            out.append(w.with_(pending=(), charging=False))
        else:
            out.append(w)
    return tuple(out), tuple(released)


@dataclass(frozen=True)
class Cancelled:
    """What a cancellation did: the workers after it, and which ids were unpicked or on board (and with whom)."""

    workers: tuple[Worker, ...]
    #: cancelled orders taken off a worker's route: order id -> worker id
    unpicked: dict[str, str]
    #: cancelled orders on board a worker (they stay there): order id -> worker id
    on_board: dict[str, str]


def cancel_orders(workers: Sequence[Worker], ids: Collection[str]) -> Cancelled:
    """Take the cancelled ``ids`` off every route; name those already on board (they stay on board)."""
    want = set(ids)
    out: list[Worker] = []
    unpicked: dict[str, str] = {}
    on_board: dict[str, str] = {}
    for w in workers:
        hit = [o.id for o in w.pending if o.id in want]
        for o in w.onboard:
            if o.id in want:
                on_board[o.id] = w.id
        if hit:
            for i in hit:
                unpicked[i] = w.id
            w = w.with_(pending=tuple(o for o in w.pending if o.id not in want))
        out.append(w)
    return Cancelled(tuple(out), unpicked, on_board)
