"""The Run page's routes: ``/api/run`` and its commands (:class:`vaplan.web.run_controller.RunController`)."""

from __future__ import annotations

from fastapi import APIRouter, Request
from starlette.concurrency import run_in_threadpool

from vaplan._checks import reject
from vaplan.web._http import NotFound, console_of, json_of
from vaplan.web.run_levels import run_levels

__all__ = ["router"]

router = APIRouter()


@router.get("/api/run")
async def run_state(request: Request):
    return console_of(request).run.snapshot()


@router.get("/api/run/levels")
async def levels(request: Request, task: str = ""):
    """The levels the slider chooses between for ``task`` (policy, predicted E per level, best level)."""
    entry = console_of(request).entry(task)
    return await run_in_threadpool(run_levels, entry.task)


@router.post("/api/run/start")
async def run_start(request: Request):
    console = console_of(request)
    doc = await json_of(request)
    entry = console.entry(str(doc.get("task", "")))
    op = doc.get("operator") or None
    cond = doc.get("condition") or None
    for k, v in (("operator", op), ("condition", cond)):
        if v is not None and (not isinstance(v, str) or len(v) > 100):
            reject(v, k, "text of at most 100 characters", place=k)
    unattended = doc.get("unattended", False)
    if not isinstance(unattended, bool):
        reject(unattended, "unattended", "true or false", shown=repr(unattended), place="unattended")
    return await run_in_threadpool(lambda: console.run.start(
        entry.task, task_id=entry.id, a_l=doc.get("a_l"), trials=doc.get("trials", 1), operator_id=op,
        condition=cond, policy=str(doc.get("policy") or "vap"), proposal_timeout=doc.get("proposal_timeout", 30.0),
        on_timeout=doc.get("on_timeout", "decline"), unattended=unattended))


@router.post("/api/run/{word}")
async def run_command(word: str, request: Request):
    run = console_of(request).run
    doc = await json_of(request)
    if word in ("hold", "resume", "stop"):
        return run.command(word)
    if word == "level":
        return run.set_level(doc.get("a_l"))
    if word == "answer":
        succ = doc.get("successor")
        reason = doc.get("reason")
        if reason is not None and not isinstance(reason, str):
            reject(reason, "reason", "text", place="reason")
        return run.answer(str(doc.get("prompt", "")), str(doc.get("outcome", "")),
                          successor=succ if isinstance(succ, str) else None, reason=reason)
    if word == "update":
        return run.update(doc.get("changes"))
    if word == "proposal":
        return run.answer_proposal(str(doc.get("proposal", "")), doc.get("approve"))
    raise NotFound(f"unknown run action {word!r}")
