"""The Plan page's routes: the console page, ``/api/info`` and ``/api/tasks/...``."""

from __future__ import annotations

import asyncio
import json
import re
import time

from fastapi import APIRouter, Request
from fastapi.responses import FileResponse, JSONResponse, Response
from starlette.concurrency import run_in_threadpool

from vaplan.errors import InputError
from vaplan.web import planview
from vaplan.web._http import (
    STATIC,
    Busy,
    TooLarge,
    body_of,
    console_of,
    json_of,
    multipart_file,
    safe_name,
)

__all__ = ["router"]

router = APIRouter()


@router.get("/", include_in_schema=False)
async def index():
    return FileResponse(str(STATIC / "index.html"), media_type="text/html",
                        headers={"cache-control": "no-store"})


@router.get("/api/info")
async def info(request: Request):
    return console_of(request).info()


@router.get("/api/tasks")
async def list_tasks(request: Request):
    return {"tasks": [e.summary() for e in console_of(request).tasks.values()]}


@router.post("/api/tasks")
async def upload(request: Request, name: str | None = None):
    """Upload a task: the body is read first (within the console's time allowance, holding no parse
    slot, so slow clients block nobody), then parsed in one of a few parse slots, the YAML parse
    stopping itself at the console's deadline."""
    console = console_of(request)
    data, name = await _read_upload(console, request, name)
    label = safe_name(name)
    if not data.strip():
        raise InputError("the uploaded file is empty", source=label)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(f"not UTF-8 text (byte {exc.start})", source=label) from None
    if not console.upload_slots.acquire(blocking=False):
        raise Busy(f"at most {console.max_concurrent_uploads} uploads at a time; retry shortly")
    held = [True]  # a parse that outlives even the backstop keeps its slot until its thread ends
    try:
        task, warns = await _parse(console, text, label, held)
    finally:
        if held[0]:
            console.upload_slots.release()
    entry = console.add_task(task, origin=f"upload: {label}", warnings_=warns)
    view = await run_in_threadpool(console.plan_of, entry, {})
    return JSONResponse(dict(entry.summary(), plan=view), status_code=201)


async def _read_upload(console, request: Request, name: str | None) -> tuple[bytes, str | None]:
    """The uploaded file's bytes and name (raw body or multipart ``file``), read within
    ``console.upload_grace`` s plus its size at ``console.min_upload_rate`` bytes/s."""
    timing = {"grace": console.upload_grace, "min_rate": console.min_upload_rate}
    ctype = request.headers.get("content-type", "")
    if ctype.startswith("multipart/form-data"):
        if request.headers.get("content-length") is None:
            raise InputError("a multipart upload needs a Content-Length", place="upload")
        raw = await body_of(request, console.max_upload + 64 * 1024, **timing)
        fname, data = multipart_file(raw, ctype)
        name = name or fname
    else:
        data = await body_of(request, console.max_upload, **timing)
    if len(data) > console.max_upload:
        raise TooLarge(f"the task file is {len(data)} bytes; the limit is {console.max_upload} bytes")
    return data, name


#: Seconds past the parse deadline after which the request gives up on a parse that did not stop
#: itself (a thread cannot be killed: it keeps its slot until it ends).
PARSE_BACKSTOP = 5.0


async def _parse(console, text: str, label: str, held: list):
    """Parse and validate an upload in a worker thread; the YAML parse stops itself at
    ``console.parse_timeout`` seconds (:func:`vaplan.loads_task`'s ``deadline``), so its slot is
    free when the client gets the answer."""
    loop = asyncio.get_running_loop()
    deadline = time.monotonic() + console.parse_timeout
    fut = loop.run_in_executor(None, lambda: planview.load_uploaded(text, name=label, deadline=deadline))
    try:
        return await asyncio.wait_for(asyncio.shield(fut), timeout=console.parse_timeout + PARSE_BACKSTOP)
    except TimeoutError:
        held[0] = False
        fut.add_done_callback(lambda _f: console.upload_slots.release())
        raise InputError(f"took longer than {console.parse_timeout:g} s to parse; simplify the file",
                         source=label) from None


@router.get("/api/tasks/{task_id}")
async def get_task(task_id: str, request: Request):
    console = console_of(request)
    entry = console.entry(task_id)
    return dict(entry.summary(), plan=await run_in_threadpool(console.plan_of, entry, {}))


@router.post("/api/tasks/{task_id}/plan")
async def replan(task_id: str, request: Request):
    console = console_of(request)
    entry = console.entry(task_id)
    doc = await json_of(request)
    return await run_in_threadpool(console.plan_of, entry, doc.get("changes"))


@router.post("/api/tasks/{task_id}/optimum")
async def force_optimum(task_id: str, request: Request):
    console = console_of(request)
    entry = console.entry(task_id)
    doc = await json_of(request)
    return await run_in_threadpool(lambda: console.plan_of(entry, doc.get("changes"), want_optimum=True))


@router.post("/api/tasks/{task_id}/why")
async def why(task_id: str, request: Request):
    console = console_of(request)
    entry = console.entry(task_id)
    doc = await json_of(request)

    def work():
        _, task, ladder, _ = console.evaluate(entry, doc.get("changes"), want_optimum=False)
        return planview.why_cell(task, ladder, doc.get("level"), doc.get("subtask"), base=entry.task)
    return await run_in_threadpool(work)


@router.get("/api/tasks/{task_id}/params")
async def params(task_id: str, request: Request, q: str = "", node: str | None = None):
    entry = console_of(request).entry(task_id)
    if node is not None:
        if node not in entry.task.nodes:
            raise InputError(f"no node {node!r}", place="node")
        return {"params": planview.parameters_of(entry.task, node)}
    return {"params": planview.search_parameters(entry.task, q[:200])}


@router.post("/api/tasks/{task_id}/graph.svg")
async def graph_svg(task_id: str, request: Request):
    """The task graph (what-if changes applied) under the plan of ``level`` (default: the optimal
    level), drawn as ``vaplan draw`` draws it."""
    console = console_of(request)
    entry = console.entry(task_id)
    doc = await json_of(request)

    def work():
        from vaplan._checks import check_level
        from vaplan.export.graph import to_svg

        _, task, ladder, _ = console.evaluate(entry, doc.get("changes"), want_optimum=False)
        level = doc.get("level")
        level = ladder.optimal_level if level is None else check_level(level, len(ladder.levels) - 1, place="level")
        lv = ladder.levels[level]
        return to_svg(task, lv.autonomous, modes=dict(lv.modes) if task.multimode else None)
    return Response(await run_in_threadpool(work), media_type="image/svg+xml")


async def _plan_file(console, entry, changes, level):
    def work():
        checked, task, ladder, opt = console.evaluate(entry, changes, want_optimum=None)
        return planview.plan_document(task, ladder, opt, level=level, changes=checked, origin=entry.origin)
    doc = await run_in_threadpool(work)
    fname = re.sub(r"[^A-Za-z0-9_-]+", "_", entry.task.name).strip("_") or "plan"
    return Response(json.dumps(doc, indent=2), media_type="application/json",
                    headers={"content-disposition": f'attachment; filename="{fname}-plan.json"'})


@router.get("/api/tasks/{task_id}/plan.json")
async def plan_json_get(task_id: str, request: Request, level: int | None = None):
    console = console_of(request)
    return await _plan_file(console, console.entry(task_id), {}, level)


@router.post("/api/tasks/{task_id}/plan.json")
async def plan_json_post(task_id: str, request: Request):
    console = console_of(request)
    entry = console.entry(task_id)
    doc = await json_of(request)
    return await _plan_file(console, entry, doc.get("changes"), doc.get("level"))
