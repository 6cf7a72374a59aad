"""Why each worker got its action, and why an order was left: ``POST .../epoch?explain=true``.

The policy's own scores are recomputed for the epoch it has just decided (same state, same
code, so the same numbers): per (worker, action) the **immediate** term (the paper's reward:
``beta * new orders - minutes to drop-off``; 0 for hold, a tiny bonus for an idle AGV's charge)
and the **value** term (NeurADP: ``gamma * V(post-decision state)``; 0 for the myopic policies).
``score = immediate + value`` is the ILP's coefficient. Per worker: the chosen action with its
terms and the best few alternatives it was weighed against, each alternative's orders marked
with the worker that got them instead. Per order left unassigned: ``no_feasible_worker`` (no
worker can drop it off by its deadline, whatever else it does) or ``lost_to_better_assignment``
(some worker could have taken it; the best such option is named with the score of what that
worker did instead) or, far above the paper's size, ``pruned`` (feasible for some worker, but the
policy's scale pruning left it out of every worker's candidates).

Policies that do not score actions (Myopic-HF/RF-x, greedy, hold) and fallback answers are
explained with the immediate terms only (``basis`` says which).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from app.domain.feasibility import BatchOptions, enumerate_batches
from app.domain.model import Action, ActionKind
from app.policies.base import Decision, EpochState, PolicyBase
from app.policies.myopic import OPPORTUNITY_CHARGE, MyopicILP, immediate_scores
from app.policies.neuradp.features import KIND_ASSIGN, KIND_CHARGE, build_candidates

if TYPE_CHECKING:
    from app.policies.neuradp.policy import NeurADPPolicy

ALTERNATIVES = 3
PRUNED = "some worker could take it, but the scale pruning left it out of every worker's candidates"


def _options(policy: PolicyBase, state: EpochState) -> tuple[BatchOptions, ...]:
    """The batches the policy chose from (its scale pruning, ``nearest``; all of them without)."""
    return state.options_for(policy.nearest)


def _rows_immediate(state: EpochState, beta: float, options: tuple[BatchOptions, ...]) -> list[list[dict[str, Any]]]:
    out = []
    for w, opts in zip(state.workers, options, strict=True):
        imm = immediate_scores(opts, beta)
        rows = [{"action": "assign", "batch": j, "immediate": float(imm[j]), "value": 0.0} for j in range(len(opts))]
        h = 0.0
        rows.append({"action": "hold", "batch": -1, "immediate": h, "value": 0.0})
        if w.can_charge:
            rows.append({"action": "charge", "batch": -1, "immediate": h + OPPORTUNITY_CHARGE, "value": 0.0})
        out.append(rows)
    return out


def _rows_myopic(policy: MyopicILP, state: EpochState) -> list[list[dict[str, Any]]]:
    out = []
    for wc in policy.choices(state):
        rows = [
            {"action": "assign", "batch": j, "immediate": float(s), "value": 0.0} for j, s in enumerate(wc.batch_scores)
        ]
        rows.append({"action": "hold", "batch": -1, "immediate": float(wc.hold_score), "value": 0.0})
        if wc.charge_score is not None:
            rows.append({"action": "charge", "batch": -1, "immediate": float(wc.charge_score), "value": 0.0})
        out.append(rows)
    return out


def _rows_neuradp(policy: NeurADPPolicy, state: EpochState, beta: float) -> list[list[dict[str, Any]]]:
    cands = build_candidates(
        state,
        beta,
        max_batches=policy.max_batches,
        options=_options(policy, state),
        features=policy.net.cfg.features,
        demand=policy.net.demand_map(),
    )
    values = policy.gamma * np.asarray(policy.values(cands), dtype=np.float64)
    out: list[list[dict[str, Any]]] = [[] for _ in state.workers]
    for r in range(len(cands)):
        k = int(cands.kind[r])
        action = "assign" if k == KIND_ASSIGN else "charge" if k == KIND_CHARGE else "hold"
        out[int(cands.worker[r])].append(
            {
                "action": action,
                "batch": int(cands.batch[r]),
                "immediate": float(cands.immediate[r]),
                "value": float(values[r]),
            }
        )
    return out


def score_rows(policy: PolicyBase, state: EpochState, fallback: bool) -> tuple[str, list[list[dict[str, Any]]]]:
    """(basis, per worker its candidate actions with immediate and value terms)."""
    beta = float(policy.beta) if policy.beta is not None else state.warehouse.scenario.beta
    if not fallback:
        if isinstance(policy, MyopicILP):
            return "immediate (myopic-ilp)", _rows_myopic(policy, state)
        if policy.has_value_model:
            return "immediate + gamma * value (neuradp)", _rows_neuradp(cast("NeurADPPolicy", policy), state, beta)
    basis = (
        "immediate reward (fallback answer)" if fallback else f"immediate reward ({policy.name} ranks by its own rule)"
    )
    return basis, _rows_immediate(state, beta, _options(policy, state))


def _f(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.2f}"


def explain_epoch(
    policy: PolicyBase, state: EpochState, actions: Mapping[str, Action], decision: Decision
) -> dict[str, Any]:
    """The explanation of one decided epoch (see the module's docstring)."""
    basis, rows = score_rows(policy, state, bool(decision.fallback))
    options = _options(policy, state)
    owner: dict[str, str] = {o.id: wid for wid, a in actions.items() for o in a.orders}
    workers = [
        _worker_view(w.id, actions[w.id], opts, wrows, owner)
        for w, opts, wrows in zip(state.workers, options, rows, strict=True)
    ]
    chosen_score = {x["worker_id"]: x["chosen"]["score"] for x in workers}
    return {"basis": basis, "workers": workers, "unassigned": _unassigned(state, options, rows, owner, chosen_score)}


def _worker_view(
    wid: str, a: Action, opts: BatchOptions, wrows: list[dict[str, Any]], owner: Mapping[str, str]
) -> dict[str, Any]:
    """One worker's chosen action and the best alternatives it was weighed against."""
    ids_of = {
        j: [opts.epoch_orders.orders[i].id for i in opts.members[j, : opts.sizes[j]]]
        for j in {r["batch"] for r in wrows if r["batch"] >= 0}
    }
    chosen_ids = sorted(o.id for o in a.orders)

    def view(r: dict[str, Any]) -> dict[str, Any]:
        ids = ids_of.get(r["batch"], [])
        out = {
            "action": r["action"],
            "order_ids": ids,
            "immediate": r["immediate"],
            "value": r["value"],
            "score": r["immediate"] + r["value"],
        }
        out["taken_by"] = {oid: owner[oid] for oid in ids if owner.get(oid) not in (None, wid)}
        return out

    chosen_row = None
    for r in wrows:
        if r["action"] == a.kind.value and (
            a.kind is not ActionKind.ASSIGN or sorted(ids_of.get(r["batch"], [])) == chosen_ids
        ):
            chosen_row = r
            break
    chosen = (
        view(chosen_row)
        if chosen_row is not None
        else {
            "action": a.kind.value,
            "order_ids": chosen_ids,
            "immediate": None,
            "value": None,
            "score": None,
            "taken_by": {},
        }
    )
    others = sorted(
        (r for r in wrows if r is not chosen_row), key=lambda r: (-(r["immediate"] + r["value"]), r["batch"])
    )
    return {
        "worker_id": wid,
        "chosen": chosen,
        "alternatives": [view(r) for r in others[:ALTERNATIVES]],
        "candidates": len(wrows),
    }


def _unassigned(
    state: EpochState,
    options: tuple[BatchOptions, ...],
    rows: list[list[dict[str, Any]]],
    owner: Mapping[str, str],
    chosen_score: Mapping[str, float | None],
) -> list[dict[str, Any]]:
    """Why each order left unassigned was left: pruned, no feasible worker, or lost to a better assignment."""
    best_for: dict[str, tuple[float, str]] = {}
    for w, opts, wrows in zip(state.workers, options, rows, strict=True):
        for r in wrows:
            if r["batch"] < 0:
                continue
            s = r["immediate"] + r["value"]
            for i in opts.members[r["batch"], : opts.sizes[r["batch"]]]:
                oid = opts.epoch_orders.orders[int(i)].id
                if oid not in best_for or s > best_for[oid][0]:
                    best_for[oid] = (s, w.id)
    feasible_alone: set[str] = set()
    if options is not state.options:  # scale pruning left some feasible (worker, order) pairs out
        for w in state.workers:
            singles = enumerate_batches(state.warehouse, w, state.epoch_orders, state.now, max_size=1)
            feasible_alone.update(state.orders[int(i)].id for i in singles.members[: len(singles), 0])
    out: list[dict[str, Any]] = []
    for o in state.orders:
        if o.id in owner:
            continue
        if o.id not in best_for:
            pruned = o.id in feasible_alone
            out.append(
                {
                    "order_id": o.id,
                    "reason": "pruned" if pruned else "no_feasible_worker",
                    "detail": PRUNED if pruned else "no worker can drop it off by its deadline",
                    "best_worker": None,
                    "best_score": None,
                    "worker_chosen_score": None,
                }
            )
            continue
        s, wid = best_for[o.id]
        out.append(
            {
                "order_id": o.id,
                "reason": "lost_to_better_assignment",
                "detail": f"its best option was {wid} (score {s:.2f}); {wid} was given another action (score "
                f"{_f(chosen_score.get(wid))})",
                "best_worker": wid,
                "best_score": s,
                "worker_chosen_score": chosen_score.get(wid),
            }
        )
    return out
