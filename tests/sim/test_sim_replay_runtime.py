"""How replays run: one embedded service per process shared by every policy, and the same figures whatever runs the days."""

from __future__ import annotations

from app.domain.params import BASELINE
from sim_client.replay import ReplaySpec, close_dispatchers, run_replay

SHORT = BASELINE.replace(name="short", horizon_minutes=60.0)
TIMING = ("wall_s", "decide_ms_median", "decide_ms_p99")


def _figures(spec: ReplaySpec, **kw: object) -> dict[tuple[str, int], dict]:
    try:
        out = {(p, i): {k: v for k, v in r.to_dict().items() if k not in TIMING} for p, i, r in run_replay(spec, **kw)}  # type: ignore[arg-type]
    finally:
        close_dispatchers()
    return out


def test_one_embedded_service_serves_every_policy_with_the_direct_figures() -> None:
    """Two policies over two days on one shared embedded service give the direct transport's figures, one warehouse live at a time per policy."""
    import sim_client.replay as replay

    spec = ReplaySpec(scenario=SHORT, policies=["hf-20", "myopic-ilp"], days=2, seed=4, transport="embedded")
    direct = _figures(ReplaySpec(scenario=SHORT, policies=["hf-20", "myopic-ilp"], days=2, seed=4, transport="direct"))
    seen_services: list[object] = []
    live_counts: list[int] = []
    results = {}
    try:
        for p, i, r in run_replay(spec):
            svc = replay._EMBEDDED
            seen_services.append(svc)
            engines = svc.client._transport._app.state.service.engines  # the embedded app's served warehouses
            live_counts.append(len(engines))
            results[(p, i)] = {k: v for k, v in r.to_dict().items() if k not in TIMING}
    finally:
        close_dispatchers()
    assert results == direct
    assert all(r["seen"] > 0 for r in results.values())
    assert len({id(s) for s in seen_services}) == 1  # one service for both policies and both days
    # each policy's previous day is deleted when its next day starts: never more than one day per policy
    assert max(live_counts) <= 2
    assert replay._EMBEDDED is None  # closed with the dispatchers
