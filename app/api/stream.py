"""The live stream: ``WS /v1/warehouses/{id}/stream``, every epoch of a warehouse, in order, exactly once.

A subscriber gets a ``hello`` (the warehouse's last answered epoch, its open orders), then one
message per answered epoch (the answer and a state summary), in epoch order, each once, whichever
replica answered it (PostgreSQL: :mod:`app.api.pg_stream`; SQLite: this process's hub). With
``?from_epoch=N`` the stored epochs from index N on are sent first (after a reconnect: the index
after the last one received), then the live ones, without a gap or a repeat. The stored epochs
are the log: every epoch's message is stored with it (``service_epochs.stream_summary``), so a
message read back equals the one sent live.

Order and completeness: the subscriber is registered with the hub *before* the warehouse is read,
so every epoch (and fleet change) committed after that read reaches its queue, in commit order;
the epochs before it come from the store (``from_epoch``) or are not asked for (the hello's
``last_epoch``). Fleet changes are live only (``GET .../fleet-events`` lists them all). A queue that
overflowed (a slow reader: ``dropped`` counts what it lost) is refilled from the store at the next
epoch, so its epochs are still all sent; fleet messages lost that way are not.
"""

from __future__ import annotations

import asyncio
import contextlib
from typing import Any

from fastapi import APIRouter, WebSocket, WebSocketDisconnect

from app.api.deps import key_ok, websocket_key
from app.api.hub import StreamHub, Subscriber
from app.db import service_repo as repo
from app.engine import limits as L
from app.engine.errors import NotFound

stream = APIRouter(tags=["stream"])

#: stored epochs read per query when catching up
PAGE = 200
#: close codes after the handshake (the WebSocket's 404 and 422)
CLOSE_UNKNOWN_WAREHOUSE = 4404
CLOSE_BAD_INPUT = 4422


def parse_from_epoch(raw: str | None) -> int | None:
    """``from_epoch`` from the query (None when absent); ValueError with the reason when it is not an epoch index."""
    if raw is None:
        return None
    text = raw.strip()
    if not text.isdigit() or not text.isascii():
        raise ValueError(f"from_epoch must be an epoch index, an integer 0 ... {L.MAX_EPOCH}; got {raw!r}")
    value = int(text)
    if value > L.MAX_EPOCH:
        raise ValueError(f"from_epoch must be at most {L.MAX_EPOCH}; got {value}")
    return value


def stored_message(row: repo.StoredEpoch) -> dict[str, Any]:
    """A stored epoch as its stream message (the one sent live when it was answered)."""
    return {"type": "epoch", **row.response, "summary": row.summary}


def stored_fleet_message(warehouse_id: str, event: dict[str, Any], fleet: list[dict[str, Any]]) -> dict[str, Any]:
    """A stored fleet change as its stream message, with the workers as read now (``fleet``, ``GET .../workers``):
    the replica that made the change sends the same message, with the fleet just after it."""
    worker = next((w for w in fleet if w["id"] == event["worker_id"]), None)
    return {
        "type": "fleet",
        "warehouse_id": warehouse_id,
        **event,
        "worker": worker if worker is not None else event["worker"],
        "fleet": fleet,
    }


class _Sender:
    """One subscriber's socket: sends messages, tracks the last epoch sent, catches up from the store."""

    def __init__(self, websocket: WebSocket, service: Any, sub: Subscriber, last_sent: int, last_fleet: int) -> None:
        self.ws = websocket
        self.service = service
        self.sub = sub
        self.last_sent = last_sent  # -1: none yet
        self.last_fleet = last_fleet  # the last fleet change sent, or before the subscription

    async def send(self, message: dict[str, Any]) -> None:
        if self.sub.dropped:
            message = {**message, "dropped": self.sub.dropped}
        await self.ws.send_json(message)
        self.sub.delivered += 1

    async def catch_up(self, upto: int | None = None) -> None:
        """Send every stored epoch after the last one sent (up to ``upto``: the live queue has the later ones), oldest
        first."""
        wid = self.sub.warehouse_id
        while True:
            after = self.last_sent
            rows = await self.service.read(
                lambda s, after=after: repo.stream_epochs(s, warehouse_id=wid, after=after, limit=PAGE, upto=upto)
            )
            for row in rows:
                await self.send(stored_message(row))
                self.last_sent = row.epoch
            if len(rows) < PAGE:
                return

    async def relay(self, reader: asyncio.Task[None]) -> None:
        """Send the live messages until the client leaves (``reader`` ends) or the warehouse is deleted: an epoch
        already sent, or a fleet change the subscriber's read already included, is skipped; epochs a full queue
        lost are sent from the store first."""
        sub = self.sub
        seen_dropped = sub.dropped
        while True:
            getter = asyncio.create_task(sub.queue.get())
            done, _ = await asyncio.wait({getter, reader}, return_when=asyncio.FIRST_COMPLETED)
            if getter not in done:
                getter.cancel()
                return
            msg = getter.result()
            if msg is None:
                await self.ws.close(code=1001, reason="warehouse deleted")
                return
            if msg.get("type") == "epoch":
                if sub.dropped != seen_dropped:  # the queue lost messages: the epochs among them come from the store
                    seen_dropped = sub.dropped
                    await self.catch_up()
                if int(msg["epoch"]) <= self.last_sent:
                    continue
                self.last_sent = int(msg["epoch"])
            elif msg.get("type") == "fleet" and isinstance(msg.get("seq"), int):
                if msg["seq"] <= self.last_fleet:  # one this subscriber's read of the warehouse already included
                    continue
                self.last_fleet = msg["seq"]
            await self.send(msg)


async def _admitted(websocket: WebSocket) -> tuple[bool, int | None]:
    """(whether the socket may subscribe, its ``from_epoch``): a missing or wrong key refuses the handshake,
    a bad ``from_epoch`` closes the socket with 4422."""
    supplied = websocket_key(websocket)
    if not key_ok(websocket.app.state.settings, supplied):
        await websocket.close(code=1008, reason="missing API key" if supplied is None else "invalid API key")
        return False, None
    try:
        return True, parse_from_epoch(websocket.query_params.get("from_epoch"))
    except ValueError as exc:
        # a close code needs an open socket: accept, then close with 4422 (the WebSocket's 422)
        await websocket.accept()
        await websocket.close(code=CLOSE_BAD_INPUT, reason=str(exc)[:120])
        return False, None


@stream.websocket("/v1/warehouses/{warehouse_id}/stream")
async def warehouse_stream(websocket: WebSocket, warehouse_id: str) -> None:
    """Every epoch's decisions and a state summary, as JSON, to every subscriber, in epoch order, once each.

    Key: the ``X-API-Key`` / bearer header or the ``api_key`` query (browsers cannot set
    headers on a WebSocket); a missing or wrong key refuses the handshake (403), an unknown
    warehouse closes the socket with code 4404, a bad ``from_epoch`` with code 4422 (the reason
    says what is wrong). ``from_epoch=N``: first the stored epochs with index >= N."""
    admitted, from_epoch = await _admitted(websocket)
    if not admitted:
        return
    service = websocket.app.state.service
    hub: StreamHub = websocket.app.state.hub
    sub = hub.subscribe(warehouse_id)  # before the warehouse is read: no epoch committed after the read is missed
    reader: asyncio.Task[None] | None = None
    try:
        try:
            eng = await service.fresh(warehouse_id)  # it may have been created by another replica
        except NotFound:
            await websocket.accept()
            await websocket.close(code=CLOSE_UNKNOWN_WAREHOUSE, reason="unknown warehouse")
            return
        snap = eng.snapshot()
        last = snap["last_epoch"]
        version = service.copy_version(warehouse_id)  # (created_at, last_epoch, fleet_version) of the copy just read
        fleet_seq = int(version[2] or 0) if version is not None and len(version) > 2 else 0
        await hub.attach(warehouse_id, last, fleet_seq)
        await websocket.accept()
        reader = asyncio.create_task(_drain_client(websocket))
        hello: dict[str, Any] = {
            "type": "hello",
            "warehouse_id": warehouse_id,
            "last_epoch": last,
            "open_orders": len(snap["open_orders"]),
        }
        if from_epoch is not None:
            hello["from_epoch"] = from_epoch
        await websocket.send_json(hello)
        base = last if last is not None else -1
        out = _Sender(websocket, service, sub, base if from_epoch is None else from_epoch - 1, fleet_seq)
        if from_epoch is not None and from_epoch <= base:
            await out.catch_up(upto=base)  # the stored epochs; the queue holds every later one, fleet changes in order
        await out.relay(reader)
    except (WebSocketDisconnect, RuntimeError):
        pass
    finally:
        hub.unsubscribe(sub)
        if reader is not None:
            reader.cancel()


async def _drain_client(websocket: WebSocket) -> None:
    """Read (and drop) what the client sends, until it leaves."""
    with contextlib.suppress(WebSocketDisconnect, RuntimeError):
        while True:
            await websocket.receive_text()
