"""Why orders are lost: each order of an epoch, classified by what the workers could do with it then.

An order is decided at its arrival epoch and leaves the system if it is not assigned then
(SCENARIO.md). :func:`classify` puts each of an epoch's orders in one class, from the workers as
the policy saw them and the decision it gave:

- ``taken``: the decision assigns it;
- ``passed``: some worker could have taken it alone (it is in one of that worker's feasible
  batches: kind, free capacity, every deadline on its route, the battery rule) and that worker
  was given no new order this epoch (it holds or charges): a choice of the policy;
- ``contended``: some worker could have taken it, and every one that could was given other orders;
- ``no free worker``: no worker of a kind that may take it had free capacity;
- ``out of reach``: workers of its kind had free capacity, none could deliver it by its deadline
  from where it stood (or the battery rule forbade the trip). Split by whether a worker of the
  fastest kind that may take it, standing on its pick-up node at the epoch's start, could have
  dropped it off in time (``out of reach: reachable from its node``: an order no assignment of
  this epoch could fill, but a worker standing elsewhere could) or not even then
  (``out of reach: beyond any position``).

:class:`Classified` wraps a policy and counts its orders by class over the days it plays
(``benchmarks/lost_orders.py``).
"""

from __future__ import annotations

from collections import Counter

from app.domain.model import EPS, WorkerKind
from app.policies.base import Decision, EpochState, Policy

TAKEN, PASSED, CONTENDED, NO_FREE = "taken", "passed", "contended", "no free worker"
REACHABLE, BEYOND = "out of reach: reachable from its node", "out of reach: beyond any position"
CLASSES = (TAKEN, PASSED, CONTENDED, NO_FREE, REACHABLE, BEYOND)


def classify(state: EpochState, decision: Decision) -> Counter[str]:
    """How many of the epoch's orders fall in each class under ``decision`` (module docstring)."""
    wh = state.warehouse
    taken = {o.id for a in decision.actions.values() for o in a.orders}
    able: dict[int, list[str]] = {}  # order index -> the workers that could take it alone
    for w, opts in zip(state.workers, state.options, strict=True):
        for i in {int(i) for i in opts.members[opts.sizes == 1, 0]}:
            able.setdefault(i, []).append(w.id)
    got_new = {wid for wid, a in decision.actions.items() if a.orders}
    out: Counter[str] = Counter()
    for i, o in enumerate(state.orders):
        if o.id in taken:
            out[TAKEN] += 1
        elif i in able:
            out[PASSED if any(wid not in got_new for wid in able[i]) else CONTENDED] += 1
        else:
            kinds = {w.kind for w in state.workers if not (o.human_only and w.kind is WorkerKind.AGV)}
            if not any(w.free > 0 for w in state.workers if w.kind in kinds):
                out[NO_FREE] += 1
                continue
            fastest = min(float(wh.to_dropoff_minutes[k][o.node]) for k in kinds)
            out[REACHABLE if fastest <= o.deadline - state.now + EPS else BEYOND] += 1
    return out


class Classified:
    """A policy that decides as ``inner`` and counts every epoch's orders by class in ``counts``."""

    def __init__(self, inner: Policy) -> None:
        self.inner = inner
        self.counts: Counter[str] = Counter()

    @property
    def name(self) -> str:
        return self.inner.name

    def decide(self, state: EpochState) -> Decision:
        decision = self.inner.decide(state)
        self.counts.update(classify(state, decision))
        return decision
