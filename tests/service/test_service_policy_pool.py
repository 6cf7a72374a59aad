"""The policy pool hands each policy instance to one thread at a time, explanations included."""

from __future__ import annotations

import threading

from app.engine.core import PolicyBox
from app.engine.provider import PolicyPool
from app.policies.base import Decision, EpochState, Policy, PolicyBase


class _Tracked(PolicyBase):
    """A policy that records whether it was ever used by two threads at once."""

    def __init__(self) -> None:
        self.in_use = 0
        self.overlaps = 0
        self.decided = threading.Event()
        self._lock = threading.Lock()

    def enter(self) -> None:
        with self._lock:
            self.in_use += 1
            self.overlaps += self.in_use > 1

    def leave(self) -> None:
        with self._lock:
            self.in_use -= 1

    def decide(self, state: EpochState) -> Decision:
        self.enter()
        try:
            return Decision(actions={})
        finally:
            self.leave()
            self.decided.set()


def _borrow_while_deciding(box: PolicyBox) -> _Tracked:
    def during(policy: Policy) -> _Tracked:
        assert isinstance(policy, _Tracked)
        policy.enter()
        try:
            t = threading.Thread(target=box.decide, args=(None,), daemon=True)
            t.start()
            # the decision must wait for the borrowed instance: it cannot have run meanwhile
            assert not policy.decided.wait(0.3)
        finally:
            policy.leave()
        threads.append(t)
        return policy

    threads: list[threading.Thread] = []
    policy = box.with_policy(during)
    threads[0].join(30)
    assert not threads[0].is_alive() and policy.decided.is_set()
    return policy


def test_a_full_pool_lends_its_instance_to_one_thread_at_a_time() -> None:
    """With one instance, a decision waits while the instance is borrowed (the explanation's recomputation) and then
    runs on it alone."""
    built: list[_Tracked] = []

    def factory() -> _Tracked:
        built.append(_Tracked())
        return built[-1]

    pool = PolicyPool(factory, 1)  # type: ignore[arg-type]
    policy = _borrow_while_deciding(pool)
    assert built == [policy] and policy.overlaps == 0


def test_a_plain_policy_box_lends_its_policy_under_its_lock() -> None:
    """A single shared policy is borrowed under the box's lock, so no decision overlaps the borrow."""
    policy = _borrow_while_deciding(PolicyBox(_Tracked()))  # type: ignore[arg-type]
    assert policy.overlaps == 0
