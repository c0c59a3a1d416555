"""The console's push channel ``/ws``: ``hello`` / ``state`` / ``log`` pushes and what-if re-plans."""

from __future__ import annotations

import asyncio

from fastapi import APIRouter, WebSocket, WebSocketDisconnect
from starlette.concurrency import run_in_threadpool

from vaplan._json import dumps
from vaplan.errors import InputError, VaplanError
from vaplan.web._http import console_of, parse_json
from vaplan.web.security import SUBPROTOCOL

__all__ = ["router"]

router = APIRouter()


async def _send(websocket: WebSocket, msg: dict) -> None:
    """Send ``msg`` as strict JSON (a non-finite number goes out as ``null``, never ``NaN``)."""
    await websocket.send_text(dumps(msg, separators=(",", ":")))


def _seq(value):
    """A client's ``seq`` as it may be echoed: a finite number or a short text, else ``None``."""
    if isinstance(value, bool) or value is None:
        return None
    if isinstance(value, int | float):
        return value if abs(value) < 2**53 else None
    return value[:64] if isinstance(value, str) else None


@router.websocket("/ws")
async def ws(websocket: WebSocket):
    console = console_of(websocket)
    hub, run = console.hub, console.run
    offered = websocket.scope.get("subprotocols") or []
    await websocket.accept(subprotocol=SUBPROTOCOL if SUBPROTOCOL in offered else None)
    cid, queue = hub.add(asyncio.get_running_loop())
    await _send(websocket, {"type": "hello", "state": run.snapshot(), "info": console.info()})

    async def sender():
        while True:
            msg = await queue.get()
            await _send(websocket, msg)

    out = asyncio.create_task(sender())
    try:
        while True:
            try:
                text = await websocket.receive_text()
                msg = parse_json(text, place="message")
            except (InputError, KeyError) as exc:
                why = str(exc) if isinstance(exc, InputError) else "messages must be JSON text"
                await _send(websocket, {"type": "error", "error": f"messages must be JSON objects ({why})"})
                continue
            if not isinstance(msg, dict):
                continue
            kind = msg.get("type")
            if kind == "whatif":
                seq = _seq(msg.get("seq"))
                try:
                    entry = console.entry(str(msg.get("task", "")))
                    view = await run_in_threadpool(console.plan_of, entry, msg.get("changes"))
                    await _send(websocket, {"type": "plan", "seq": seq, "plan": view})
                except VaplanError as exc:
                    await _send(websocket, {"type": "plan_error", "seq": seq, "error": str(exc)})
            elif kind == "ping":
                await _send(websocket, {"type": "pong", "seq": _seq(msg.get("seq"))})
            elif kind == "state":
                await _send(websocket, {"type": "state", "state": run.snapshot()})
    except WebSocketDisconnect:
        pass
    finally:
        out.cancel()
        remaining = hub.remove(cid)
        run.disconnected(remaining)
