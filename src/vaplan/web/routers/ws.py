"""The console's push channel ``/ws``: ``hello`` / ``state`` / ``log`` pushes and what-if re-plans."""

from __future__ import annotations

import asyncio

from fastapi import APIRouter, WebSocket, WebSocketDisconnect
from starlette.concurrency import run_in_threadpool

from vaplan.errors import InputError, VaplanError
from vaplan.web._http import console_of, parse_json
from vaplan.web.security import SUBPROTOCOL

__all__ = ["router"]

router = APIRouter()


@router.websocket("/ws")
async def ws(websocket: WebSocket):
    console = console_of(websocket)
    hub, run = console.hub, console.run
    offered = websocket.scope.get("subprotocols") or []
    await websocket.accept(subprotocol=SUBPROTOCOL if SUBPROTOCOL in offered else None)
    cid, queue = hub.add(asyncio.get_running_loop())
    await websocket.send_json({"type": "hello", "state": run.snapshot(), "info": console.info()})

    async def sender():
        while True:
            msg = await queue.get()
            await websocket.send_json(msg)

    out = asyncio.create_task(sender())
    try:
        while True:
            try:
                text = await websocket.receive_text()
                msg = parse_json(text, place="message")
            except (InputError, KeyError) as exc:
                why = str(exc) if isinstance(exc, InputError) else "messages must be JSON text"
                await websocket.send_json({"type": "error", "error": f"messages must be JSON objects ({why})"})
                continue
            if not isinstance(msg, dict):
                continue
            kind = msg.get("type")
            if kind == "whatif":
                seq = msg.get("seq")
                try:
                    entry = console.entry(str(msg.get("task", "")))
                    view = await run_in_threadpool(console.plan_of, entry, msg.get("changes"))
                    await websocket.send_json({"type": "plan", "seq": seq, "plan": view})
                except VaplanError as exc:
                    await websocket.send_json({"type": "plan_error", "seq": seq, "error": str(exc)})
            elif kind == "ping":
                await websocket.send_json({"type": "pong", "seq": msg.get("seq")})
            elif kind == "state":
                await websocket.send_json({"type": "state", "state": run.snapshot()})
    except WebSocketDisconnect:
        pass
    finally:
        out.cancel()
        remaining = hub.remove(cid)
        run.disconnected(remaining)
