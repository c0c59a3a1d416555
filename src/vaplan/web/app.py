"""The console's ASGI app (FastAPI + WebSocket push) and :func:`serve`.

HTTP API (JSON; with a token every call needs ``Authorization: Bearer`` or ``X-Vaplan-Token``):

=====================================  ==========================================================
``GET  /``                              the single-page console (Plan, Run, Data)
``GET  /api/info``                      version, tasks, limits, whether a store / executive exist
``GET|POST /api/tasks``                 list / upload a task (raw body or multipart ``file``)
``GET  /api/tasks/{id}``                the level table and cost curve of the loaded task
``POST /api/tasks/{id}/plan``           the same under what-if ``changes`` ``{path: value}``
``POST /api/tasks/{id}/why``            robot vs operator at a cell (``level``, ``subtask``)
``POST /api/tasks/{id}/optimum``        force the global optimum (branch and bound)
``GET  /api/tasks/{id}/params?q=``      search editable parameters
``GET|POST /api/tasks/{id}/plan.json``  the plan document (attachment)
``GET  /api/run``                       the run snapshot; ``POST /api/run/start|hold|resume|stop|
                                        level|answer`` drive the executive
``GET  /api/data/trials|fit|operators|compare``  the Data page
``WS   /ws``                            push (``hello``, ``state``, ``log``) and what-if re-plans
``GET  /cell/``, ``/cell/state``,       with ``--cell``: the teleop widget + HUD, its state, its
``POST /cell/command``                  stick / button / click commands (vaplan.sim.cell.teleop)
=====================================  ==========================================================
"""


import asyncio
import contextlib
import json
import os
import re
import tempfile
import threading
from collections.abc import Callable, Iterable, Sequence
from importlib import resources
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from vaplan.errors import InputError, VaplanError, require
from vaplan.model import Task
from vaplan.web import dataview, planview
from vaplan.web.run import Hub, RunController
from vaplan.web.security import (
    SUBPROTOCOL,
    check_bind,
    host_allowed,
    token_from_headers,
    token_from_subprotocols,
    token_ok,
)

__all__ = ["create_app", "serve", "start_in_thread", "Console", "DEFAULT_MAX_UPLOAD", "demo_tasks"]

#: Largest accepted task upload (bytes).
DEFAULT_MAX_UPLOAD = 2 * 1024 * 1024
#: Largest JSON request body (bytes).
MAX_JSON = 1024 * 1024
_STATIC = resources.files("vaplan.web") / "static"
_NAME_RE = re.compile(r"[^A-Za-z0-9._ -]+")


def _safe_name(name: str | None) -> str:
    """A display label from a client-supplied file name: base name only, tame characters."""
    base = (name or "upload.yaml").replace("\\", "/").rsplit("/", 1)[-1]
    base = _NAME_RE.sub("_", base).strip(" .") or "upload.yaml"
    return base[:80]


class Console:
    """The server-side state shared by every request and tab."""

    def __init__(self, *, token: str | None, max_upload: int, store: str | None, demo: bool,
                 run: RunController, hub: Hub, max_tasks: int = 50) -> None:
        self.token = token
        self.max_upload = max_upload
        self.store_url = store
        self.demo = demo
        self.cell: str | None = None
        self.run = run
        self.hub = hub
        self.max_tasks = max_tasks
        self.tasks: dict[str, planview.TaskEntry] = {}
        self._store = None
        self._store_lock = threading.Lock()
        self._lock = threading.Lock()

    def add_task(self, task: Task, *, origin: str, warnings_: tuple[str, ...] = ()) -> planview.TaskEntry:
        entry = planview.TaskEntry(task, origin=origin, warnings_=warnings_)
        with self._lock:
            if len(self.tasks) >= self.max_tasks:  # forget the oldest upload
                oldest = next((k for k, e in self.tasks.items() if e.origin.startswith("upload")), None)
                if oldest is None:
                    raise InputError(f"at most {self.max_tasks} tasks may be loaded", place="upload")
                del self.tasks[oldest]
            self.tasks[entry.id] = entry
        return entry

    def entry(self, task_id: str) -> planview.TaskEntry:
        e = self.tasks.get(task_id)
        if e is None:
            raise _NotFound(f"no task {task_id!r} is loaded")
        return e

    def store(self):
        if self.store_url is None:
            raise _NotFound("no trial store: start the console with --store S (or --demo)")
        with self._store_lock:
            if self._store is None:
                from vaplan.data import open_store

                self._store = open_store(self.store_url)
            return self._store

    def info(self) -> dict[str, Any]:
        from vaplan import __version__

        return {"version": __version__, "demo": self.demo, "tasks": [e.summary() for e in self.tasks.values()],
                "store": self.store_url is not None, "run_available": self.run.modules_factory is not None,
                "max_upload": self.max_upload, "token": self.token is not None,
                "filters": list(dataview.FILTER_KEYS), "group_keys": list(dataview.GROUP_KEYS),
                "cell": self.cell}


class _NotFound(VaplanError):
    pass


# -- access control (pure ASGI: covers HTTP and WebSocket alike) ---------------------------------
_LOADER = """<!doctype html><html lang="en"><head><meta charset="utf-8"><title>vaplan console: token</title>
<meta name="viewport" content="width=device-width, initial-scale=1">
<style>body{font:15px system-ui,sans-serif;background:#f4f6f9;color:#1c2430;display:grid;place-items:center;
height:100vh;margin:0}form{background:#fff;padding:28px 32px;border-radius:10px;box-shadow:0 2px 12px #0002;
width:340px}h1{font-size:18px;margin:0 0 12px}input{width:100%;box-sizing:border-box;padding:8px;margin:8px 0 14px;
font:inherit}button{background:#1f5fbf;color:#fff;border:0;border-radius:6px;padding:8px 16px;font:inherit}
#err{color:#b3261e;min-height:1.2em}</style></head><body>
<form id="f"><h1>vaplan console</h1><div>This console is protected by a token. It is sent in a request header
(never a cookie) and kept only in this tab.</div><input id="tok" type="password" autocomplete="off"
placeholder="token" aria-label="token" autofocus><button type="submit">Open console</button><div id="err"></div></form>
<script>
async function boot(tok){
  const h={"Authorization":"Bearer "+tok};
  const r=await fetch("/",{headers:h});
  if(r.status===401){sessionStorage.removeItem("vaplan-token");document.getElementById("err").textContent="wrong token";return;}
  sessionStorage.setItem("vaplan-token",tok);
  const [html,css,js]=await Promise.all([r.text(),fetch("/static/style.css",{headers:h}).then(x=>x.text()),
                                         fetch("/static/app.js",{headers:h}).then(x=>x.text())]);
  const doc=new DOMParser().parseFromString(html,"text/html");
  document.title=doc.title;document.head.innerHTML="";const st=document.createElement("style");st.textContent=css;
  document.head.appendChild(st);document.body.className=doc.body.className;document.body.innerHTML=doc.body.innerHTML;
  document.body.querySelectorAll("script").forEach(s=>s.remove());
  const sc=document.createElement("script");sc.textContent=js;document.body.appendChild(sc);
}
document.getElementById("f").addEventListener("submit",e=>{e.preventDefault();boot(document.getElementById("tok").value);});
const saved=sessionStorage.getItem("vaplan-token");if(saved)boot(saved);
</script></body></html>"""


class _Guard:
    """Token (header only, constant time), Host (DNS rebinding) and Origin (cross-site) checks."""

    def __init__(self, app, *, token: str | None, allowed_hosts: frozenset[str] | None) -> None:
        self.app = app
        self.token = token
        self.allowed_hosts = allowed_hosts

    async def __call__(self, scope, receive, send):
        kind = scope["type"]
        if kind not in ("http", "websocket"):
            return await self.app(scope, receive, send)
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope.get("headers", [])}
        problem = None
        if not host_allowed(headers.get("host"), self.allowed_hosts):
            problem = (403, "host not allowed")
        elif (kind == "websocket" or scope.get("method") not in ("GET", "HEAD")) and not _same_origin(headers):
            problem = (403, "cross-origin request refused")
        elif self.token is not None:
            given = token_from_headers(headers)
            if given is None and kind == "websocket":
                given = token_from_subprotocols(headers.get("sec-websocket-protocol"))
            if not token_ok(given, self.token):
                problem = (401, "missing or wrong token (send Authorization: Bearer <token> or X-Vaplan-Token)")
        if problem is None:
            return await self.app(scope, receive, send)
        if kind == "websocket":
            await send({"type": "websocket.close", "code": 1008, "reason": problem[1]})
            return
        status, text = problem
        path = scope.get("path", "")
        if status == 401 and scope.get("method") == "GET" and path in ("/", "/index.html") \
                and "text/html" in headers.get("accept", ""):
            body, ctype = _LOADER.encode(), b"text/html; charset=utf-8"
        else:
            body, ctype = json.dumps({"error": text}).encode(), b"application/json"
        hdrs = [(b"content-type", ctype), (b"content-length", str(len(body)).encode()),
                (b"cache-control", b"no-store")]
        if status == 401:
            hdrs.append((b"www-authenticate", b'Bearer realm="vaplan"'))
        await send({"type": "http.response.start", "status": status, "headers": hdrs})
        await send({"type": "http.response.body", "body": body})


def _same_origin(headers: dict[str, str]) -> bool:
    origin = headers.get("origin")
    if not origin:
        return True
    if origin == "null":
        return False
    try:
        netloc = urlsplit(origin).netloc.lower()
    except ValueError:
        return False
    return netloc == headers.get("host", "").lower()


# -- the app -------------------------------------------------------------------------------------
def demo_tasks() -> list[Path]:
    """The bundled example tasks the demo opens."""
    base = Path(str(resources.files("vaplan") / "examples"))
    names = ("bin_picking_uncluttered.yaml", "disinfection.yaml", "pick_and_place_vap.yaml",
             "bin_picking_cluttered.yaml", "disinfection_low_performer.yaml")
    return [base / n for n in names if (base / n).exists()]


def _seed_demo_store(url: str, task: Task) -> None:
    """Fill an empty demo store with synthetic trials: three sessions (``trial_index`` 1-3, as the
    thesis' Table 6.3 columns) of three operators running every ladder level."""
    import pyarrow as pa

    from vaplan.data import open_store, synth

    st = open_store(url)
    try:
        if st.count() == 0:
            for k in (1, 2, 3):
                table = synth(task, trials=24 * len(vaplan_levels(task)), operators=3, seed=7 + k, levels="all",
                              skill_sd=0.15, trial_prefix=f"demo-t{k}-")
                table = table.set_column(table.schema.get_field_index("trial_index"), "trial_index",
                                         pa.array([k] * table.num_rows, pa.int64()))
                st.add_events(table.to_pylist(), task=task, source=f"demo session {k}")
    finally:
        st.close()


def vaplan_levels(task: Task):
    import vaplan

    return vaplan.levels(task).levels


def _recorder_for(url: str | None):
    """The Run page's recorder: a crash-safe journal forwarding to the trial store at ``url``
    (SQLite or PostgreSQL, :func:`vaplan.runtime.open_recorder`)."""
    if url is None:
        return None
    from vaplan.runtime import open_recorder

    return open_recorder(url)


def create_app(*, tasks: Iterable[Task | str | os.PathLike] = (), store: str | None = None,
               token: str | None = None, demo: bool = False,
               modules_factory: Callable[[Task], Any] | None = None, recorder: Any = None,
               speed: float | None = None, max_upload: int = DEFAULT_MAX_UPLOAD,
               allowed_hosts: Iterable[str] | None = None, robot: Any = None, warm: bool = True,
               cell: str | None = None, cell_seed: int = 0, ros1: bool = False):
    """Build the console app.

    Parameters
    ----------
    tasks : tasks or task files
        Opened at start (files are read by the server; clients only ever refer to them by id).
    store : str, optional
        Trial store path or URL (``vaplan.data.open_store``); the Run page records into it.
    token : str, optional
        Require this token on every HTTP and WebSocket call (see :mod:`vaplan.web.security`).
    demo : bool
        Simulated robot (``vaplan.sim.SimulatedModules``) and the bundled examples; with no
        ``store`` a temporary one pre-filled with synthetic trials.
    modules_factory : callable(Task) -> module provider, optional
        The executive's modules for a task (manual modes are answered in the browser).
    speed : float, optional
        Wall seconds per unit of simulated duration (demo default 0.15).
    max_upload : int
        Largest task upload in bytes.
    allowed_hosts : iterable of str, optional
        Accepted ``Host`` header names (DNS-rebinding guard); ``None`` accepts any.
    cell : "uncluttered" | "cluttered", optional
        The simulated picking cell (:mod:`vaplan.web.cellview`): opens its bin-picking task first; the
        Run page executes it on the MuJoCo cell, the manual modules done by a live human in the
        teleop widget served under ``/cell/`` (same access rules) and shown in ``#teleop-slot``.
    cell_seed : int
        Layout seed of the cell.
    ros1 : bool
        Show and drive a running ROS 1 executive under ``/ros/`` (:mod:`vaplan.web.rosview`).
    """
    require("fastapi", "web")
    from fastapi import FastAPI, Request, WebSocket, WebSocketDisconnect
    from fastapi.responses import FileResponse, JSONResponse, Response
    from fastapi.staticfiles import StaticFiles
    from starlette.concurrency import run_in_threadpool

    import vaplan
    from vaplan.model import load_task

    if token is not None and not token.strip():
        raise InputError("the token must not be empty", place="--token")
    task_list = list(tasks)
    cell_parts = None
    if cell is not None:
        if modules_factory is not None:
            raise InputError("cell and modules_factory are exclusive", place="--cell")
        from vaplan.web.cellview import cell_setup

        cell_parts = cell_setup(cell, seed=cell_seed)
        task_list = [cell_parts["task"], *task_list]
        modules_factory = cell_parts["modules_factory"]
        if speed is None:
            speed = 0.5
    if demo and not task_list:
        task_list = list(demo_tasks())
    if demo and store is None:
        store = os.path.join(tempfile.mkdtemp(prefix="vaplan-demo-"), "demo.db")
    loaded: list[tuple[Task, str]] = []
    for t in task_list:
        if isinstance(t, Task):
            loaded.append((t, f"python: {t.name}"))
        else:
            loaded.append((load_task(t), f"file: {os.path.basename(os.fspath(t))}"))
    if demo and store is not None and loaded:
        _seed_demo_store(store, loaded[0][0])
    if demo and modules_factory is None:
        from vaplan.sim import SimulatedModules

        def modules_factory(task):
            return SimulatedModules(task)
    if speed is None:
        speed = 0.15 if demo else None
    if recorder is None:
        recorder = _recorder_for(store)
    hub = Hub()
    run = RunController(hub, modules_factory=modules_factory, recorder=recorder, speed=speed, robot=robot)
    console = Console(token=token, max_upload=max_upload, store=store, demo=demo, run=run, hub=hub)
    console.cell = cell
    for t, origin in loaded:
        console.add_task(t, origin=origin)

    @contextlib.asynccontextmanager
    async def lifespan(app):
        if warm:  # compile the numba kernels and build the planners before the first click
            def _warm():
                for e in list(console.tasks.values()):
                    with contextlib.suppress(Exception):
                        e.evaluate({})
            threading.Thread(target=_warm, name="vaplan-console-warm", daemon=True).start()
        yield
        run.shutdown()

    app = FastAPI(title="vaplan console", version=vaplan.__version__, docs_url=None, redoc_url=None,
                  openapi_url=None, lifespan=lifespan)
    app.state.console = console
    if cell_parts is not None:
        from vaplan.web.cellview import CELL_PREFIX

        app.include_router(cell_parts["router"], prefix=CELL_PREFIX)  # inside the guard: same token rules
        app.state.cell = cell_parts["session"]
    if ros1:
        from vaplan.web import rosview

        app.include_router(rosview.router(), prefix=rosview.ROS_PREFIX)  # inside the guard: same token rules

    @app.exception_handler(VaplanError)
    async def _vaplan_error(request, exc):
        status = 404 if isinstance(exc, _NotFound) else 413 if isinstance(exc, _TooLarge) else 422
        return JSONResponse({"error": str(exc)}, status_code=status)

    async def body_of(request: Request, limit: int) -> bytes:
        n = request.headers.get("content-length")
        if n is not None:
            try:
                if int(n) > limit:
                    raise _TooLarge(f"request body of {int(n)} bytes exceeds the limit of {limit} bytes")
            except ValueError:
                raise InputError("bad Content-Length", place="request") from None
        chunks, size = [], 0
        async for chunk in request.stream():
            size += len(chunk)
            if size > limit:
                raise _TooLarge(f"request body exceeds the limit of {limit} bytes")
            chunks.append(chunk)
        return b"".join(chunks)

    async def json_of(request: Request) -> dict[str, Any]:
        raw = await body_of(request, MAX_JSON)
        if not raw:
            return {}
        try:
            doc = json.loads(raw)
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise InputError(f"the request body is not valid JSON: {exc}", place="request") from None
        if not isinstance(doc, dict):
            raise InputError("the request body must be a JSON object", place="request")
        return doc

    def evaluate(entry, changes, *, want_optimum=None, need_task=True):
        checked = planview.check_changes(entry.task, changes)
        task, ladder, opt = entry.evaluate(checked, want_optimum=want_optimum, need_task=need_task)
        return checked, task, ladder, opt

    def plan_of(entry, changes, *, want_optimum=None) -> dict[str, Any]:
        # the level table needs only the structure: the base task (no with_values per slider move)
        checked, task, ladder, opt = evaluate(entry, changes, want_optimum=want_optimum, need_task=False)
        return planview.plan_view(task, ladder, opt, entry_id=entry.id, changes=checked)

    # -- pages ---------------------------------------------------------------------------------
    @app.get("/", include_in_schema=False)
    async def index():
        return FileResponse(str(_STATIC / "index.html"), media_type="text/html",
                            headers={"cache-control": "no-store"})

    app.mount("/static", StaticFiles(directory=str(_STATIC)), name="static")

    @app.get("/api/info")
    async def info():
        return console.info()

    # -- tasks ---------------------------------------------------------------------------------
    @app.get("/api/tasks")
    async def list_tasks():
        return {"tasks": [e.summary() for e in console.tasks.values()]}

    @app.post("/api/tasks")
    async def upload(request: Request, name: str | None = None):
        ctype = request.headers.get("content-type", "")
        if ctype.startswith("multipart/form-data"):
            if request.headers.get("content-length") is None:
                raise InputError("a multipart upload needs a Content-Length", place="upload")
            raw = await body_of(request, console.max_upload + 64 * 1024)
            fname, data = _multipart_file(raw, ctype)
            name = name or fname
        else:
            data = await body_of(request, console.max_upload)
        if len(data) > console.max_upload:
            raise _TooLarge(f"the task file is {len(data)} bytes; the limit is {console.max_upload} bytes")
        label = _safe_name(name)
        if not data.strip():
            raise InputError("the uploaded file is empty", source=label)
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise InputError(f"not UTF-8 text (byte {exc.start})", source=label) from None
        task, warns = await run_in_threadpool(planview.load_uploaded, text, name=label)
        entry = console.add_task(task, origin=f"upload: {label}", warnings_=warns)
        return JSONResponse(dict(entry.summary(), plan=await run_in_threadpool(plan_of, entry, {})), status_code=201)

    @app.get("/api/tasks/{task_id}")
    async def get_task(task_id: str):
        entry = console.entry(task_id)
        return dict(entry.summary(), plan=await run_in_threadpool(plan_of, entry, {}))

    @app.post("/api/tasks/{task_id}/plan")
    async def replan(task_id: str, request: Request):
        entry = console.entry(task_id)
        doc = await json_of(request)
        return await run_in_threadpool(plan_of, entry, doc.get("changes"))

    @app.post("/api/tasks/{task_id}/optimum")
    async def force_optimum(task_id: str, request: Request):
        entry = console.entry(task_id)
        doc = await json_of(request)
        return await run_in_threadpool(plan_of, entry, doc.get("changes"), want_optimum=True)

    @app.post("/api/tasks/{task_id}/why")
    async def why(task_id: str, request: Request):
        entry = console.entry(task_id)
        doc = await json_of(request)

        def work():
            _, task, ladder, _ = evaluate(entry, doc.get("changes"), want_optimum=False)
            return planview.why_cell(task, ladder, doc.get("level"), doc.get("subtask"), base=entry.task)
        return await run_in_threadpool(work)

    @app.get("/api/tasks/{task_id}/params")
    async def params(task_id: str, q: str = "", node: str | None = None):
        entry = console.entry(task_id)
        if node is not None:
            if node not in entry.task.nodes:
                raise InputError(f"no node {node!r}", place="node")
            return {"params": planview.parameters_of(entry.task, node)}
        return {"params": planview.search_parameters(entry.task, q[:200])}

    async def plan_file(entry, changes, level):
        def work():
            checked, task, ladder, opt = evaluate(entry, changes, want_optimum=None)
            return planview.plan_document(task, ladder, opt, level=level, changes=checked, origin=entry.origin)
        doc = await run_in_threadpool(work)
        fname = re.sub(r"[^A-Za-z0-9_-]+", "_", entry.task.name).strip("_") or "plan"
        return Response(json.dumps(doc, indent=2), media_type="application/json",
                        headers={"content-disposition": f'attachment; filename="{fname}-plan.json"'})

    @app.get("/api/tasks/{task_id}/plan.json")
    async def plan_json_get(task_id: str, level: int | None = None):
        return await plan_file(console.entry(task_id), {}, level)

    @app.post("/api/tasks/{task_id}/plan.json")
    async def plan_json_post(task_id: str, request: Request):
        entry = console.entry(task_id)
        doc = await json_of(request)
        return await plan_file(entry, doc.get("changes"), doc.get("level"))

    # -- run -----------------------------------------------------------------------------------
    @app.get("/api/run")
    async def run_state():
        return run.snapshot()

    @app.post("/api/run/start")
    async def run_start(request: Request):
        doc = await json_of(request)
        entry = console.entry(str(doc.get("task", "")))
        op = doc.get("operator") or None
        cond = doc.get("condition") or None
        for k, v in (("operator", op), ("condition", cond)):
            if v is not None and (not isinstance(v, str) or len(v) > 100):
                raise InputError(f"{k} must be text of at most 100 characters", place=k)
        return await run_in_threadpool(lambda: run.start(
            entry.task, task_id=entry.id, a_l=doc.get("a_l"), trials=doc.get("trials", 1), operator_id=op,
            condition=cond, policy=str(doc.get("policy") or "vap"), proposal_timeout=doc.get("proposal_timeout", 30.0),
            on_timeout=doc.get("on_timeout", "decline")))

    @app.post("/api/run/{word}")
    async def run_command(word: str, request: Request):
        doc = await json_of(request)
        if word in ("hold", "resume", "stop"):
            return run.command(word)
        if word == "level":
            return run.set_level(doc.get("a_l"))
        if word == "answer":
            succ = doc.get("successor")
            reason = doc.get("reason")
            if reason is not None and not isinstance(reason, str):
                raise InputError("reason must be text", place="reason")
            return run.answer(str(doc.get("prompt", "")), str(doc.get("outcome", "")),
                              successor=succ if isinstance(succ, str) else None, reason=reason)
        if word == "update":
            return run.update(doc.get("changes"))
        if word == "proposal":
            return run.answer_proposal(str(doc.get("proposal", "")), doc.get("approve"))
        raise _NotFound(f"unknown run action {word!r}")

    # -- data ----------------------------------------------------------------------------------
    def data_task(request: Request) -> Task:
        tid = request.query_params.get("task")
        if not tid:
            raise InputError("choose a task (the skeleton the trials belong to)", place="task")
        return console.entry(tid).task

    @app.get("/api/data/trials")
    async def data_trials(request: Request):
        where = dataview.parse_filters(request.query_params)
        tid = request.query_params.get("task")
        task = console.entry(tid).task if tid else None
        return await run_in_threadpool(dataview.trials_view, console.store(), task, where)

    @app.get("/api/data/fit")
    async def data_fit(request: Request, attribution: str = "local"):
        task = data_task(request)
        where = dataview.parse_filters(request.query_params)
        return await run_in_threadpool(lambda: dataview.fit_view(console.store(), task, where, attribution=attribution))

    @app.get("/api/data/operators")
    async def data_operators(request: Request):
        task = data_task(request)
        where = dataview.parse_filters(request.query_params)
        return await run_in_threadpool(dataview.operator_plans, console.store(), task, where)

    @app.get("/api/data/compare")
    async def data_compare(request: Request, by: str = "trial_index", refit: bool = False):
        task = data_task(request)
        where = dataview.parse_filters(request.query_params)
        return await run_in_threadpool(lambda: dataview.compare_view(console.store(), task, where, by=by, refit=refit))

    # -- push ----------------------------------------------------------------------------------
    @app.websocket("/ws")
    async def ws(websocket: WebSocket):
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
                    msg = await websocket.receive_json()
                except (json.JSONDecodeError, UnicodeDecodeError, KeyError):
                    await websocket.send_json({"type": "error", "error": "messages must be JSON objects"})
                    continue
                if not isinstance(msg, dict):
                    continue
                kind = msg.get("type")
                if kind == "whatif":
                    seq = msg.get("seq")
                    try:
                        entry = console.entry(str(msg.get("task", "")))
                        view = await run_in_threadpool(plan_of, entry, msg.get("changes"))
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

    return _Guard(app, token=token, allowed_hosts=frozenset(h.lower() for h in allowed_hosts)
                  if allowed_hosts is not None else None)


class _TooLarge(VaplanError):
    pass


def _multipart_file(raw: bytes, ctype: str) -> tuple[str | None, bytes]:
    """The first file part of a multipart/form-data body (python-multipart's parser)."""
    require("python_multipart", "web")
    from python_multipart.multipart import parse_options_header

    _, params = parse_options_header(ctype)
    boundary = params.get(b"boundary")
    if not boundary:
        raise InputError("multipart upload without a boundary", place="upload")
    from python_multipart import MultipartParser

    parts: list[dict] = []
    cur: dict = {}

    def on_part_begin():
        cur.clear()
        cur.update(headers={}, data=[], hname=b"", hval=b"")

    def on_header_field(data, start, end):
        cur["hname"] += data[start:end]

    def on_header_value(data, start, end):
        cur["hval"] += data[start:end]

    def on_header_end():
        cur["headers"][cur["hname"].lower()] = cur["hval"]
        cur["hname"], cur["hval"] = b"", b""

    def on_part_data(data, start, end):
        cur["data"].append(data[start:end])

    def on_part_end():
        parts.append({"headers": dict(cur["headers"]), "data": b"".join(cur["data"])})

    parser = MultipartParser(boundary, {"on_part_begin": on_part_begin, "on_header_field": on_header_field,
                                        "on_header_value": on_header_value, "on_header_end": on_header_end,
                                        "on_part_data": on_part_data, "on_part_end": on_part_end})
    try:
        parser.write(raw)
        parser.finalize()
    except Exception as exc:  # noqa: BLE001 - malformed multipart is bad input
        raise InputError(f"malformed multipart upload: {exc}", place="upload") from None
    for p in parts:
        disp = p["headers"].get(b"content-disposition", b"")
        _, dp = parse_options_header(disp)
        if b"filename" in dp or dp.get(b"name") == b"file":
            fn = dp.get(b"filename")
            return (fn.decode("utf-8", "replace") if fn else None), p["data"]
    raise InputError("no file part in the multipart upload (field 'file')", place="upload")


def _loopback_names(host: str) -> frozenset[str] | None:
    from vaplan.web.security import is_loopback

    if is_loopback(host):
        return frozenset({"127.0.0.1", "localhost", "::1", host.strip("[]").lower()})
    return None


def start_in_thread(app, *, host: str = "127.0.0.1", port: int = 0, token: str | None = None):
    """Run ``app`` with uvicorn in a daemon thread; returns ``(server, base_url)`` once listening
    (``server.should_exit = True`` stops it). For tests and benchmarks."""
    uvicorn = require("uvicorn", "web")
    check_bind(host, token)
    config = uvicorn.Config(app, host=host, port=port, log_level="warning", ws_max_size=MAX_JSON,
                            lifespan="on", access_log=False)
    server = uvicorn.Server(config)
    th = threading.Thread(target=server.run, name="vaplan-console-server", daemon=True)
    th.start()
    import time

    deadline = time.monotonic() + 20
    while not server.started:
        if not th.is_alive() or time.monotonic() > deadline:
            raise InputError("the console server did not start", place=f"{host}:{port}")
        time.sleep(0.02)
    sock = server.servers[0].sockets[0].getsockname()
    server.thread = th
    h = f"[{host}]" if ":" in host else host
    return server, f"http://{h}:{sock[1]}"


def serve(*, host: str = "127.0.0.1", port: int = 8000, token: str | None = None,
          tasks: Sequence[str | os.PathLike] = (), store: str | None = None, demo: bool = False,
          print_fn: Callable[[str], None] = print, **options: Any) -> None:
    """Check the bind rules, build the app and serve it until interrupted (``vaplan serve``)."""
    uvicorn = require("uvicorn", "web")
    check_bind(host, token)
    app = create_app(tasks=tasks, store=store, token=token, demo=demo,
                     allowed_hosts=_loopback_names(host), **options)
    h = f"[{host}]" if ":" in host else host
    print_fn(f"vaplan console on http://{h}:{port}/" + (" (token required)" if token else "")
             + (" -- demo: simulated robot" if demo else ""))
    config = uvicorn.Config(app, host=host, port=port, log_level="warning", ws_max_size=MAX_JSON,
                            lifespan="on", access_log=False)
    uvicorn.Server(config).run()
