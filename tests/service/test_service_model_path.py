"""Where the service finds NeurADP's models: the shipped ones from the package, wherever it starts."""

from __future__ import annotations

from pathlib import Path

import httpx
import pytest
from api_helpers import ROOT, fleet
from service_helpers import API_KEY, make_settings

from app.engine.errors import InputError
from app.engine.provider import PolicyProvider
from app.main import create_app
from app.settings import Settings, shipped_models_dir


async def test_a_service_started_in_another_folder_decides_with_the_shipped_model(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Started from a folder without models/ and no DISPATCH_MODEL_PATH, the service answers a NeurADP epoch."""
    monkeypatch.delenv("DISPATCH_MODEL_PATH", raising=False)
    monkeypatch.chdir(tmp_path)
    settings = make_settings(tmp_path)
    assert Path(settings.model_path) == shipped_models_dir() == ROOT / "models"
    app = create_app(settings)
    body = {"id": "w1", "layout": "grid-10x10", "fleet": fleet(5, 5), "policy": {"name": "neuradp"}}
    async with (
        app.router.lifespan_context(app),
        httpx.AsyncClient(
            transport=httpx.ASGITransport(app=app), base_url="http://test", headers={"X-API-Key": API_KEY}
        ) as client,
    ):
        r = await client.post("/v1/warehouses", json=body)
        assert r.status_code == 201, r.text
        r = await client.post(
            "/v1/warehouses/w1/epoch", json={"epoch": 0, "time": 0.0, "orders": [{"id": "o1", "node": 33}]}
        )
        assert r.status_code == 200, r.text
    solve = r.json()["solve"]
    assert solve["policy"] == "neuradp" and solve["fallback"] is False and solve["model_version"]
    assert "o1" in {o for d in r.json()["decisions"] for o in d["new_order_ids"]}


def _refusal(settings: Settings) -> str:
    with pytest.raises(InputError) as caught:
        PolicyProvider(settings).get("neuradp", None, None)
    [(_, message)] = caught.value.errors
    return message


def test_a_missing_model_is_named_by_its_absolute_path(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A model folder without the baseline model, or a relative path that is no folder, is refused with the
    absolute path of the file looked for."""
    monkeypatch.chdir(tmp_path)
    empty = tmp_path / "empty"
    empty.mkdir()
    message = _refusal(Settings(model_path=str(empty), api_key=API_KEY))
    assert f"NeurADP model {empty / 'neuradp-baseline.pt'} not found" in message
    message = _refusal(Settings(model_path="models", api_key=API_KEY))
    assert f"NeurADP model {tmp_path / 'models.pt'} not found" in message
