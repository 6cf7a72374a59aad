"""The learning rule's pieces: TD targets, joint greedy choices, target-network updates.

The TD target of worker i's previous post-decision state, from an experience whose next
epoch has candidates ``c`` (Algorithm 3 of the paper):

    y_i = r_i(a*) + gamma * V_eval(post-decision state of i under a*)

where ``a*`` is the joint action the assignment ILP picks on ``r + gamma * V_choose``; with
``V_choose = V_eval = V_target`` this is the paper's rule, with ``V_choose = V_online`` and
``V_eval = V_target`` double-Q. With target-policy smoothing (``target_noise`` of the config)
``a*`` is picked on ``r + gamma * V_choose + |noise|``, the noise drawn like the exploration
noise, and ``y`` still reads the noise-free ``r + gamma * V_eval``: the value of a noisy
greedy action, at most the greedy maximum. A terminal experience (after the day's last epoch)
has target 0 for every worker.

The joint choice is cheap when the ILP separates: if every worker's own best action uses
orders no other worker's best action uses, those per-worker maxima are the ILP's optimum
(their sum bounds every joint answer from above and is attained), so the solver runs only
when two workers' best batches share an order, once per such epoch
(:func:`joint_best_rows_many`). Measured (``benchmarks/training_targets.py --checkpoint``, a
network trained 30 days, where 98 % of the sampled epochs need the ILP): one solve per epoch
takes 450 ms per gradient step of 32 experiences, one CP-SAT model holding all of a step's
epochs 1,158 ms, past the 1 s limit, so that model could stop before its optimum; it also
read the ``-1`` padding of one-order batches, offset per epoch, as the previous epoch's highest
order, so its epochs were coupled and its targets lower than the exact ones (docs/training.md).
"""

from __future__ import annotations

import numpy as np
import torch

from app.policies.ilp import solve_assignment
from app.policies.neuradp.features import KIND_ASSIGN, KIND_HOLD, Candidates
from app.policies.neuradp.policy import chosen_rows, worker_choices


def per_worker_best(cands: Candidates, coef: np.ndarray) -> np.ndarray:
    """Each worker's row of largest coefficient (first one on ties); hold only where the battery rule allows it."""
    n_w = len(cands.order_sets)
    bounds = np.searchsorted(cands.worker, np.arange(n_w + 1))
    if cands.hold_ok is not None and not all(cands.hold_ok):
        coef = np.where((cands.kind == KIND_HOLD) & ~np.asarray(cands.hold_ok, dtype=bool)[cands.worker], -np.inf, coef)
    return np.array(
        [int(bounds[w]) + int(np.argmax(coef[bounds[w] : bounds[w + 1]])) for w in range(n_w)], dtype=np.int64
    )


def separable_rows(
    cands: Candidates, values: np.ndarray, gamma: float, noise: np.ndarray | None = None
) -> np.ndarray | None:
    """The per-worker best rows when no two of them share an order (then they are the ILP optimum), else None."""
    coef = cands.immediate + gamma * values
    rows = per_worker_best(cands, coef if noise is None else coef + noise)
    used: set[int] = set()
    for w, r in enumerate(rows):
        if cands.kind[r] != KIND_ASSIGN:
            continue
        j = int(r - np.searchsorted(cands.worker, w))  # assign rows come first, in batch order
        for o in cands.order_sets[w][j]:
            if o < 0:  # padding
                continue
            if o in used:
                return None
            used.add(int(o))
    return rows


def joint_best_rows(
    cands: Candidates, values: np.ndarray, gamma: float, *, time_limit_s: float = 1.0, noise: np.ndarray | None = None
) -> tuple[np.ndarray, bool]:
    """Rows of the ILP's best joint action on ``immediate + gamma * values (+ noise)``; also whether the solver ran."""
    rows = separable_rows(cands, values, gamma, noise)
    if rows is not None:
        return rows, False
    res = solve_assignment(worker_choices(cands, values, gamma, noise), time_limit_s=time_limit_s)
    return chosen_rows(cands, res), True


def joint_best_rows_many(
    items: list[tuple[Candidates, np.ndarray]],
    gamma: float,
    *,
    time_limit_s: float = 1.0,
    noises: list[np.ndarray | None] | None = None,
) -> list[tuple[np.ndarray, bool]]:
    """:func:`joint_best_rows` of each epoch (the ILP for the epochs that do not separate, one solve each).

    The epochs' ILPs share no variable or constraint, so each is solved on its own: a small
    model reaches its optimum in milliseconds, one model of all of them took longer than the
    time limit (module docstring). ``noises``: per epoch, noise added to its coefficients (or None).
    """
    ns = noises if noises is not None else [None] * len(items)
    return [
        joint_best_rows(c, v, gamma, time_limit_s=time_limit_s, noise=n) for (c, v), n in zip(items, ns, strict=True)
    ]


def td_target(
    cands: Candidates | None,
    n_workers: int,
    v_choose: np.ndarray | None,
    v_eval: np.ndarray | None,
    gamma: float,
    *,
    time_limit_s: float = 1.0,
) -> tuple[np.ndarray, bool]:
    """Per-worker TD targets of one experience (see the module docstring); also whether the ILP ran."""
    if cands is None:
        return np.zeros(n_workers, dtype=np.float32), False
    assert v_choose is not None and v_eval is not None
    rows, solved = joint_best_rows(cands, v_choose, gamma, time_limit_s=time_limit_s)
    return (cands.immediate[rows] + gamma * v_eval[rows]).astype(np.float32), solved


@torch.no_grad()
def hard_update(target: torch.nn.Module, online: torch.nn.Module) -> None:
    """Copy the online network's weights into the target network."""
    for pt, pm in zip(target.parameters(), online.parameters(), strict=True):
        pt.copy_(pm)


@torch.no_grad()
def soft_update(target: torch.nn.Module, online: torch.nn.Module, tau: float) -> None:
    """``theta_target <- (1 - tau) * theta_target + tau * theta_online``."""
    for pt, pm in zip(target.parameters(), online.parameters(), strict=True):
        pt.mul_(1.0 - tau).add_(pm, alpha=tau)
