"""``sim_client watch URL``: print a warehouse's live stream; ``sim_client serve``: run the service."""

from __future__ import annotations

import json
from typing import Annotated
from urllib.parse import urlsplit, urlunsplit

import typer

from app.settings import environment, export_api_key
from sim_client.console import fail


def stream_url(url: str, warehouse: str | None) -> str:
    """The WebSocket URL of a stream: a full ``.../stream`` URL, or a base URL plus ``--warehouse``."""
    parts = urlsplit(url)
    scheme = {"http": "ws", "https": "wss", "ws": "ws", "wss": "wss"}.get(parts.scheme)
    if scheme is None:
        raise typer.BadParameter(f"expected an http(s):// or ws(s):// URL, got {url!r}")
    path = parts.path.rstrip("/")
    if not path.endswith("/stream"):
        if not warehouse:
            raise typer.BadParameter("give the stream URL (…/v1/warehouses/ID/stream) or --warehouse ID")
        path = f"{path}/v1/warehouses/{warehouse}/stream"
    return urlunsplit((scheme, parts.netloc, path, parts.query, ""))


def format_message(msg: dict) -> str:
    """One line per stream message."""
    if msg.get("type") == "hello":
        resume = f", from epoch {msg['from_epoch']}" if msg.get("from_epoch") is not None else ""
        return (
            f"connected to {msg['warehouse_id']}: last epoch {msg['last_epoch']}, "
            f"{msg['open_orders']} open orders{resume}"
        )
    s = msg.get("summary", {})
    solve = msg.get("solve", {})
    acts = {"assign": 0, "charge": 0, "hold": 0}
    for d in msg.get("decisions", []):
        acts[d["action"]] = acts.get(d["action"], 0) + 1
    line = (
        f"epoch {msg['epoch']:>4} t={msg['time']:7.1f}  new {s.get('new_orders', 0):>3}  assigned "
        f"{s.get('assigned_orders', 0):>3}"
        f"  unassigned {len(msg.get('unassigned_order_ids', [])):>3}  at risk "
        f"{len(msg.get('at_risk_order_ids', [])):>2}"
        f"  open {s.get('open_orders', 0):>3}  assign/charge/hold {acts['assign']}/{acts['charge']}/{acts['hold']}"
        f"  solve {solve.get('solve_ms', 0.0):6.1f} ms{'  FALLBACK' if solve.get('fallback') else ''}"
    )
    if msg.get("dropped"):
        line += f"  ({msg['dropped']} messages dropped: this client is slow)"
    return line


def watch(
    url: Annotated[
        str,
        typer.Argument(help="stream URL (ws://HOST:PORT/v1/warehouses/ID/stream) or the service URL with --warehouse"),
    ],
    warehouse: Annotated[str | None, typer.Option(help="warehouse id, when URL is the service's base URL")] = None,
    api_key: Annotated[str | None, typer.Option(help="API key (default $DISPATCH_API_KEY)")] = None,
    count: Annotated[int | None, typer.Option(help="stop after this many epoch messages")] = None,
    raw: Annotated[bool, typer.Option("--json", help="print each message as JSON")] = False,
    from_epoch: Annotated[
        int | None,
        typer.Option(
            "--from-epoch",
            min=0,
            help="first the stored epochs from this index on (resume after a reconnect), then the live ones",
        ),
    ] = None,
) -> None:
    """Print a warehouse's live stream of decisions, one line per epoch."""
    from websockets.exceptions import ConnectionClosed, InvalidStatus
    from websockets.sync.client import connect

    target = stream_url(url, warehouse)
    if from_epoch is not None:
        target += ("&" if "?" in target else "?") + f"from_epoch={from_epoch}"
    key = (api_key or environment().api_key or "").strip()
    if not key:
        fail("no API key: pass --api-key or set DISPATCH_API_KEY")
    seen = 0
    try:
        with connect(target, additional_headers={"X-API-Key": key}, open_timeout=10) as ws:
            for text in ws:
                msg = json.loads(text)
                typer.echo(json.dumps(msg) if raw else format_message(msg))
                if msg.get("type") == "epoch":
                    seen += 1
                    if count is not None and seen >= count:
                        break
    except InvalidStatus as exc:
        fail(f"the service refused the stream ({exc.response.status_code})")
    except ConnectionClosed as exc:
        reason = exc.rcvd.reason if exc.rcvd else "connection closed"
        if exc.rcvd and exc.rcvd.code in (1008, 4404, 4422):
            fail(f"the service refused the stream ({reason})")
        typer.echo(f"stream ended: {reason}")
    except OSError as exc:
        fail(f"cannot reach {target}: {exc}")
    except KeyboardInterrupt:
        pass


#: the help of ``sim_client serve``
SERVE_HELP = (
    "Run the dispatch service (settings from DISPATCH_* variables) with uvicorn; "
    "DISPATCH_API_KEY is required (or --dev)."
)


def serve(
    host: Annotated[str, typer.Option(help="interface to listen on")] = "127.0.0.1",
    port: Annotated[int, typer.Option(help="port")] = 8000,
    workers: Annotated[int, typer.Option(help="uvicorn worker processes (keep 1 with SQLite)")] = 1,
    dev: Annotated[
        bool,
        typer.Option(
            "--dev", help="development only: without DISPATCH_API_KEY, generate a random key and print it once"
        ),
    ] = False,
) -> None:
    """Run the dispatch service with uvicorn (the command's help: ``SERVE_HELP``)."""
    import secrets

    import uvicorn

    if not (environment().api_key or "").strip():
        if not dev:
            fail("DISPATCH_API_KEY is not set: export a secret key (or pass --dev for a throw-away one)")
        key = secrets.token_urlsafe(24)
        export_api_key(key)
        typer.echo(f"development key (this run only): {key}")
    uvicorn.run("app.main:app", host=host, port=port, workers=workers, log_level=environment().log_level.lower())
