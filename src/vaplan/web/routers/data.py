"""The Data page's routes: ``/api/data/trials|fit|operators|compare`` (:mod:`vaplan.web.dataview`)."""

from __future__ import annotations

from fastapi import APIRouter, Request
from starlette.concurrency import run_in_threadpool

from vaplan.errors import InputError
from vaplan.model import Task
from vaplan.web import dataview
from vaplan.web._http import BadRequest, console_of

__all__ = ["router"]

router = APIRouter()


def _filters(request: Request):
    """The Data page's filters; a malformed one is a 400 (e.g. ``level`` past the 64-bit range)."""
    try:
        return dataview.parse_filters(request.query_params)
    except InputError as exc:
        raise BadRequest(str(exc)) from None


def _task(request: Request) -> Task:
    tid = request.query_params.get("task")
    if not tid:
        raise InputError("choose a task (the skeleton the trials belong to)", place="task")
    return console_of(request).entry(tid).task


@router.get("/api/data/trials")
async def data_trials(request: Request):
    console = console_of(request)
    where = _filters(request)
    tid = request.query_params.get("task")
    task = console.entry(tid).task if tid else None
    return await run_in_threadpool(dataview.trials_view, console.store(), task, where)


@router.get("/api/data/fit")
async def data_fit(request: Request, attribution: str = "local"):
    task = _task(request)
    where = _filters(request)
    store = console_of(request).store()
    return await run_in_threadpool(lambda: dataview.fit_view(store, task, where, attribution=attribution))


@router.get("/api/data/operators")
async def data_operators(request: Request):
    task = _task(request)
    where = _filters(request)
    return await run_in_threadpool(dataview.operator_plans, console_of(request).store(), task, where)


@router.get("/api/data/compare")
async def data_compare(request: Request, by: str = "trial_index", refit: bool = False):
    task = _task(request)
    where = _filters(request)
    store = console_of(request).store()
    return await run_in_threadpool(lambda: dataview.compare_view(store, task, where, by=by, refit=refit))
