"""Schemathesis (``st run``) against the live service under uvicorn: fixed seed, a CI-sized budget."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import httpx
import pytest
from service_helpers import API_KEY, Server, fleet

ST = shutil.which("st", path=str(Path(sys.executable).parent)) or shutil.which("st")
SEED = "20261215"
MAX_EXAMPLES = "20"


def _clear(server: Server) -> None:
    """Delete every warehouse but the default ``w1`` (a phase's created ids would make the next phase's 409s)."""
    with httpx.Client(base_url=server.url, headers={"X-API-Key": API_KEY}) as c:
        for item in c.get("/v1/warehouses", params={"limit": 500}).json()["items"]:
            if item["id"] != "w1":
                assert c.delete(f"/v1/warehouses/{item['id']}").status_code == 204


# Fuzzing would otherwise reuse ids read from earlier answers (the default warehouse's "w1") in new
# bodies, so every "create" is a 409 and no valid input gets through.
CONFIG = """
[phases.fuzzing.extra-data-sources]
responses = false
"""


def _st(
    server: Server, workdir: Path, *extra: str, phases: str = "examples,coverage,fuzzing", parameters: str = ""
) -> tuple[int, str]:
    _clear(server)
    config = workdir / "schemathesis.toml"
    config.write_text(CONFIG + parameters)
    cmd = [
        str(ST),
        "--config-file",
        str(config),
        "run",
        f"{server.url}/openapi.json",
        "-H",
        f"X-API-Key: {API_KEY}",
        "--seed",
        SEED,
        "--max-examples",
        MAX_EXAMPLES,
        "--phases",
        phases,
        "--generation-database",
        "none",
        "--no-color",
        "--request-timeout",
        "30",
        *extra,
    ]
    r = subprocess.run(cmd, cwd=workdir, capture_output=True, timeout=400)
    return r.returncode, r.stdout.decode() + r.stderr.decode()


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory):
    """uvicorn with a default warehouse ``w1`` (so the epoch routes have something to answer), shared by the
    module's runs (each run first deletes every other warehouse)."""
    definition = {"layout": "grid-10x10", "fleet": fleet(2, 2), "policy": {"name": "greedy"}}
    srv = Server(
        tmp_path_factory.mktemp("st") / "st.db",
        DISPATCH_DEFAULT_WAREHOUSE=json.dumps(definition),
        DISPATCH_DEFAULT_WAREHOUSE_ID="w1",
    ).start()
    try:
        yield srv
    finally:
        srv.stop()


def _cases(out: str) -> int:
    m = re.search(r"(\d+) generated", out)
    return int(m.group(1)) if m else 0


@pytest.mark.skipif(ST is None, reason="schemathesis (a dev dependency) is not installed")
@pytest.mark.parametrize("phases", ["examples,coverage", "fuzzing"])
def test_schemathesis_finds_no_server_error_and_no_schema_mismatch(live: Server, tmp_path: Path, phases: str) -> None:
    """Every operation, positive and negative data: no 5xx, every answer matches its response schema, every
    schema-violating request is refused, and no "schema validation mismatch" warning."""
    rc, out = _st(
        live,
        tmp_path,
        "--checks",
        "not_a_server_error,response_schema_conformance,negative_data_rejection",
        phases=phases,
    )
    assert rc == 0, out
    assert _cases(out) > 200, out
    assert "Schema validation mismatch" not in out, out


@pytest.mark.skipif(ST is None, reason="schemathesis (a dev dependency) is not installed")
def test_schemathesis_on_an_existing_warehouse(live: Server, tmp_path: Path) -> None:
    """With the path pointing at the live warehouse (so epochs are really decided): no 5xx, answers match their schemas,
    no validation-mismatch warning."""
    parameters = '[parameters]\nwarehouse_id = "w1"\n'
    rc, out = _st(
        live,
        tmp_path,
        "--checks",
        "not_a_server_error,response_schema_conformance",
        "--mode",
        "positive",
        parameters=parameters,
    )
    assert rc == 0, out
    assert _cases(out) > 100, out
    assert "Schema validation mismatch" not in out, out
