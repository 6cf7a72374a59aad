"""`sim_client replay`'s options: each unusable flag is one error line before anything runs; the policy context."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from app.domain.params import BASELINE
from sim_client.cli import app
from sim_client.policies import PolicyContext
from sim_client.spec import ReplaySpec
from sim_client.transports import Transport

runner = CliRunner()


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--transport", "carrier-pigeon"], "--transport must be embedded, http or direct, got 'carrier-pigeon'"),
        (["--transport", "http"], "--transport http needs --url http://HOST:PORT"),
        (["--hold-reward", "maybe"], "--hold-reward must be 'zero' or 'route', got 'maybe'"),
        (
            ["--hold-reward", "route"],
            "--hold-reward is an experiment option of the direct transport (add --transport direct)",
        ),
        (["--ray-address", "auto"], "--ray-address needs --ray"),
        (["--semantics", "nope"], "--semantics: "),
        (["--policy", " , "], "--policy: give a policy name, a comma-separated list, or 'all'"),
    ],
)
def test_unusable_replay_flag_is_one_error_line_with_exit_code_2(extra: list[str], message: str) -> None:
    """A transport, hold reward, Ray address, semantics or policy list that cannot be used exits 2 with one line
    naming it."""
    args = ["replay", "--days", "1", "--no-db", *(["--policy", "hf-20"] if "--policy" not in extra else []), *extra]
    res = runner.invoke(app, args)
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.strip().splitlines() if ln.strip()]
    assert lines == [lines[0]] and lines[0].startswith("error: ") and message in lines[0], res.output


def test_a_policy_context_builds_each_decision_maker_once_and_shares_it_with_no_other_context() -> None:
    """A context hands out one decision maker per policy and options until close(); another context builds its own."""
    spec = ReplaySpec(scenario=BASELINE, policies=["hf-20"], days=1, transport="direct")
    assert spec.transport is Transport.direct
    first, second = PolicyContext(), PolicyContext()
    built = first.dispatcher(spec, "hf-20")
    assert first.dispatcher(spec, "hf-20") is built
    assert second.dispatcher(spec, "hf-20") is not built
    first.close()
    assert first.dispatcher(spec, "hf-20") is not built
    assert first.embedded is None
