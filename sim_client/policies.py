"""The decision maker of a replayed day, built from the replay's spec, and the per-process context that keeps them.

A :class:`PolicyContext` holds what a process builds once and reuses for every day it simulates: the parsed
inputs of a replay (:class:`~sim_client.spec.DaySource`), one decision maker per (policy, transport,
options) (a policy object, or a dispatcher of the service) and the embedded service they share. Each
day then gets a fresh policy state or a fresh warehouse on the service. The CLI process and the pool
workers forked from it use :func:`process_context` (a forked worker inherits its parent's); a Ray actor
holds one of its own. ``close()`` stops the embedded service and the HTTP clients.
"""

from __future__ import annotations

from typing import Any

from app.domain.params import Scenario
from app.policies.base import Policy
from app.policies.registry import make_policy
from sim_client.spec import DaySource, ReplaySpec
from sim_client.transports import EmbeddedService, Transport, replay_dispatcher

#: the cache key of a decision maker: (policy, transport, url, its options)
DispatcherKey = tuple[str, str, str | None, str]


def dispatcher_options(spec: ReplaySpec, policy: str) -> tuple[DispatcherKey, dict[str, Any]]:
    """The cache key of a replay's decision maker for ``policy`` and the options it is built with.

    The options (e.g. the model file) are part of the key: two replays in one process with different
    models must not share a decision maker."""
    kwargs = dict(spec.policy_kwargs.get(policy, {}))
    if policy == "neuradp" and "model_path" not in kwargs and spec.transport is Transport.direct:
        kwargs["scenario"] = spec.scenario  # no model named: the scenario's own shipped model, else the baseline's
    return (policy, spec.transport.value, spec.url, repr(sorted(kwargs.items()))), kwargs


def build_policies(spec: ReplaySpec) -> dict[str, Policy]:
    """The policy objects of ``spec``'s policies, built here so that a bad option or a mismatched model is
    refused before anything runs; without a model NeurADP takes the scenario's own shipped model."""
    made: dict[str, Policy] = {}
    for name in spec.policies:
        extra: dict[str, Any] = {"scenario": spec.scenario} if name == "neuradp" else {}
        made[name] = make_policy(name, **spec.policy_kwargs.get(name, {}), **extra)
    return made


class PolicyContext:
    """One process's replay inputs, decision makers and embedded service (see the module's docstring)."""

    def __init__(self) -> None:
        self._dispatchers: dict[DispatcherKey, Policy] = {}
        self._policies: dict[tuple[str, str, str], Policy] = {}
        self._source: DaySource | None = None
        self._source_key: str | None = None
        self._scenario_sources: dict[tuple[str, int], DaySource] = {}
        #: the embedded service shared by every policy's dispatcher (started on first use)
        self.embedded: EmbeddedService | None = None

    # ------------------------------------------------------------------ inputs
    def source(self, spec: ReplaySpec) -> DaySource:
        """The inputs of ``spec``, parsed once per context."""
        key = _source_key(spec)
        if self._source is None or key != self._source_key:
            self._source = DaySource(spec)
            self._source_key = key
        return self._source

    def use_source(self, spec: ReplaySpec, source: DaySource) -> None:
        """Use ``source`` (parsed elsewhere, e.g. by a Ray driver) as the inputs of ``spec``."""
        self._source = source
        self._source_key = _source_key(spec)

    def scenario_source(self, sc: Scenario, seed: int, days: int) -> DaySource:
        """The generated days ``0 .. days-1`` of scenario ``sc`` and order seed ``seed`` (kept per scenario)."""
        key = (repr(sc), seed)
        if key not in self._scenario_sources or self._scenario_sources[key].spec.days < days:
            self._scenario_sources[key] = DaySource(ReplaySpec(scenario=sc, policies=[], days=days, seed=seed))
        return self._scenario_sources[key]

    # ------------------------------------------------------------------ decision makers
    def policy(self, name: str, *, scope: object = None, **kwargs: Any) -> Policy:
        """The policy object ``name`` built with ``kwargs``, once per context and ``scope`` (e.g. the scenario it
        plays)."""
        key = (name, repr(scope), repr(sorted(kwargs.items())))
        if key not in self._policies:
            self._policies[key] = make_policy(name, **kwargs)
        return self._policies[key]

    def dispatcher(self, spec: ReplaySpec, policy: str) -> Policy:
        """The decision maker of ``policy`` in ``spec``'s replay: a policy object (direct) or a service dispatcher."""
        key, kwargs = dispatcher_options(spec, policy)
        if key not in self._dispatchers:
            if spec.transport is Transport.direct:
                self._dispatchers[key] = make_policy(policy, **kwargs)
            else:
                options = spec.policy_kwargs.get(policy, {})
                self._dispatchers[key] = replay_dispatcher(spec.transport, policy, spec.url, options, self._shared)
        return self._dispatchers[key]

    def adopt(self, spec: ReplaySpec, policies: dict[str, Policy]) -> None:
        """Reuse already built policy objects as the direct transport's decision makers of ``spec``."""
        if spec.transport is Transport.direct:
            for name, pol in policies.items():
                self._dispatchers[dispatcher_options(spec, name)[0]] = pol

    def _shared(self) -> EmbeddedService:
        if self.embedded is None:
            self.embedded = EmbeddedService()
        return self.embedded

    def close(self) -> None:
        """Stop the embedded service and the HTTP clients of this context (it can be used again afterwards)."""
        for d in self._dispatchers.values():
            close = getattr(d, "close", None)
            if close is not None:
                close()
        self._dispatchers.clear()
        if self.embedded is not None:
            self.embedded.close()
            self.embedded = None


def _source_key(spec: ReplaySpec) -> str:
    return repr((spec.scenario, spec.days, spec.seed, spec.first_day, spec.orders_file, spec.fleet_file, spec.columns))


_PROCESS: PolicyContext | None = None


def process_context() -> PolicyContext:
    """This process's context (created on first use; a forked pool worker starts with a copy of its parent's)."""
    global _PROCESS
    if _PROCESS is None:
        _PROCESS = PolicyContext()
    return _PROCESS
