"""The console's app factory (:func:`create_app`: FastAPI + WebSocket push) and :func:`serve`.

HTTP API (JSON; with a token every call needs ``Authorization: Bearer`` or ``X-Vaplan-Token``):

===============================================  =========================================================
``GET  /``                                       the single-page console (Plan, Run, Data)
``GET  /api/info``                               version, tasks, limits, whether a store / executive exist
``GET|POST /api/tasks``                          list / upload a task (raw body or multipart ``file``)
``GET  /api/tasks/{id}``                         the level table and cost curve of the loaded task
``POST /api/tasks/{id}/plan``                    the same under what-if ``changes`` ``{path: value}``
``POST /api/tasks/{id}/why``                     robot vs operator at a cell (``level``, ``subtask``)
``POST /api/tasks/{id}/optimum``                 force the global optimum (branch and bound)
``GET  /api/tasks/{id}/params?q=``               search editable parameters
``GET|POST /api/tasks/{id}/plan.json``           the plan document (attachment)
``GET  /api/run``                                the run snapshot; ``POST /api/run/start|hold|resume|stop|
                                                 level|answer`` drive the executive
``GET  /api/run/levels?task=``                   the Run page's levels: policy, E per level, best level
``GET  /api/data/trials|fit|operators|compare``  the Data page
``WS   /ws``                                     push (``hello``, ``state``, ``log``) and what-if re-plans
``GET  /cell/``, ``/cell/state``,                with ``--cell``: the teleop widget + HUD, its state, its
``POST /cell/command``                           stick / button / click commands (routers.teleop)
``GET  /study/``, ``/study/api/...``              with ``--study``: the Study page and its API (studyview)
===============================================  =========================================================

The routes live in :mod:`vaplan.web.routers` (one module per page), the guard, body limits and
multipart parsing in :mod:`vaplan.web._http`, the shared state in :mod:`vaplan.web.console`.
"""

import contextlib
import errno
import os
import tempfile
import threading
from collections.abc import Callable, Iterable, Sequence
from typing import Any

from vaplan.errors import InputError, require
from vaplan.model import Task
from vaplan.web._http import DEFAULT_MAX_UPLOAD, MAX_JSON, STATIC, Guard, install_errors
from vaplan.web.console import Console, demo_tasks, file_labels, recorder_for, seed_demo_store
from vaplan.web.hub import Hub
from vaplan.web.run_controller import RunController
from vaplan.web.security import check_bind, check_token

__all__ = ["create_app", "serve", "start_in_thread", "Console", "DEFAULT_MAX_UPLOAD", "demo_tasks"]


def create_app(*, tasks: Iterable[Task | str | os.PathLike] = (), store: str | None = None,
               token: str | None = None, demo: bool = False,
               modules_factory: Callable[[Task], Any] | None = None, recorder: Any = None,
               speed: float | None = None, max_upload: int = DEFAULT_MAX_UPLOAD,
               allowed_hosts: Iterable[str] | None = None, robot: Any = None, warm: bool = True,
               cell: str | None = None, cell_seed: int = 0, ros1: bool = False, study: str | None = None):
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
    recorder : recorder, optional
        Where runs are recorded (default: one for ``store``).
    speed : float, optional
        Wall seconds per unit of simulated duration (demo default 0.15).
    max_upload : int
        Largest task upload in bytes.
    allowed_hosts : iterable of str, optional
        Accepted ``Host`` header names (DNS-rebinding guard); ``None`` accepts any.
    robot : optional
        The robot side of the Run page (default :class:`vaplan.runtime.SimRobot`).
    warm : bool
        Compile the Numba kernels and build the planners in a background thread at start, before
        the first click.
    cell : "uncluttered" | "cluttered" | "disinfection", optional
        A simulated cell (:mod:`vaplan.web.cellview`): the picking cell's condition or the door cell;
        opens its task first; the Run page executes it on the MuJoCo cell, the manual modules done by
        a live human in the teleop widget served under ``/cell/`` (same access rules) and shown in
        ``#teleop-slot``.
    cell_seed : int
        Layout seed of the cell.
    ros1 : bool
        Show and drive a running ROS 1 executive under ``/ros/`` (:mod:`vaplan.web.rosview`).
    study : str, optional
        A study directory (``vaplan study init``): the Study page under ``/study/``
        (:mod:`vaplan.web.studyview`).

    Returns
    -------
    ASGI application
        The console app behind its guard (token, ``Host`` and ``Origin`` checks).
    """
    require("fastapi", "web")
    from fastapi import FastAPI
    from fastapi.staticfiles import StaticFiles

    import vaplan

    check_token(token)
    task_list = list(tasks)
    runs: list[RunController] = []  # the run controller, made below, before the app serves a request
    cell_parts = None
    if cell is not None:
        cell_parts = _cell_parts(cell, cell_seed, modules_factory, held=lambda: runs[0].holding)
        task_list = [cell_parts["task"], *task_list]
        modules_factory = cell_parts["modules_factory"]
        if speed is None:
            speed = 0.5
    if demo and not task_list:
        task_list = list(demo_tasks())
    if demo and store is None:
        store = os.path.join(tempfile.mkdtemp(prefix="vaplan-demo-"), "demo.db")
    loaded = _load_tasks(task_list)
    if demo:
        modules_factory = _demo_modules(store, loaded, modules_factory)
    if speed is None:
        speed = 0.15 if demo else None
    console, run = _console(loaded, token=token, max_upload=max_upload, store=store, demo=demo, cell=cell,
                            modules_factory=modules_factory, recorder=recorder, speed=speed, robot=robot)
    runs.append(run)
    parts: dict[str, Any] = {"study": None}  # what the lifespan closes (the Study page's desk)
    app = FastAPI(title="vaplan console", version=vaplan.__version__, docs_url=None, redoc_url=None,
                  openapi_url=None, lifespan=_lifespan(console, run, warm, parts))
    app.state.console = console
    install_errors(app)
    parts["study"] = _include_routes(app, cell_parts, study, ros1)
    app.mount("/static", StaticFiles(directory=str(STATIC)), name="static")
    return Guard(app, token=token, allowed_hosts=frozenset(h.lower() for h in allowed_hosts)
                 if allowed_hosts is not None else None)


def _cell_parts(cell: str, seed: int, modules_factory: Any, *, held: Callable[[], bool]) -> dict[str, Any]:
    """The simulated cell's task, modules, teleop router and session (``held``: whether the run
    holds, so the cell's clock stops)."""
    if modules_factory is not None:
        raise InputError("cell and modules_factory are exclusive", place="--cell")
    from vaplan.web.cellview import cell_setup

    return cell_setup(cell, seed=seed, paused=held)


def _load_tasks(task_list: Iterable[Task | str | os.PathLike]) -> list[tuple[Task, str]]:
    """Each task with its origin label; a file is loaded and refused as ``vaplan check`` refuses
    a never-ending loop."""
    import vaplan
    from vaplan.model import load_task

    task_list = list(task_list)
    loaded: list[tuple[Task, str]] = []
    files = iter(file_labels([t for t in task_list if not isinstance(t, Task)]))
    for t in task_list:
        if isinstance(t, Task):
            loaded.append((t, f"python: {t.name}"))
        else:
            task = load_task(t)
            vaplan.engine.refuse_never_ending_loops(task, source=os.fspath(t))  # as `vaplan check`
            loaded.append((task, f"file: {next(files)}"))
    return loaded


def _demo_modules(store: str | None, loaded: list[tuple[Task, str]], modules_factory: Any) -> Any:
    """The demo: its store pre-filled with synthetic trials of the first task, and simulated
    modules unless others are given."""
    if store is not None and loaded:
        seed_demo_store(store, loaded[0][0])
    if modules_factory is None:
        from vaplan.sim import SimulatedModules

        def modules_factory(task):
            return SimulatedModules(task)
    return modules_factory


def _console(loaded: list[tuple[Task, str]], *, token: str | None, max_upload: int, store: str | None,
             demo: bool, cell: str | None, modules_factory: Any, recorder: Any, speed: float | None,
             robot: Any) -> tuple[Console, RunController]:
    """The shared state of the app (its tasks, store, run controller and hub)."""
    if recorder is None:
        recorder = recorder_for(store)
    hub = Hub()
    run = RunController(hub, modules_factory=modules_factory, recorder=recorder, speed=speed, robot=robot)
    console = Console(token=token, max_upload=max_upload, store=store, demo=demo, run=run, hub=hub)
    console.cell = cell
    if store is not None:  # the Data page shows each task its own trials
        run.on_trial = lambda trial_id, task: console.store().tag_trials([trial_id], task)
    for t, origin in loaded:
        console.add_task(t, origin=origin)
    return console, run


def _lifespan(console: Console, run: RunController, warm: bool, parts: dict[str, Any]):
    """The app's lifespan: warm the planners up at start (``warm``); stop the run and close the
    Study page's desk at shutdown."""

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
        if parts["study"] is not None:
            parts["study"]["desk"].close()

    return lifespan


def _include_routes(app: Any, cell_parts: dict[str, Any] | None, study: str | None, ros1: bool) -> dict | None:
    """The pages' routers, in matching order: the cell's teleop, the Study page, the ROS view, then
    tasks, run, data and the WebSocket. Returns the Study page's parts (or ``None``)."""
    from vaplan.web.routers import data as data_routes
    from vaplan.web.routers import run as run_routes
    from vaplan.web.routers import tasks as task_routes
    from vaplan.web.routers import ws as ws_routes

    if cell_parts is not None:
        from vaplan.web.cellview import CELL_PREFIX

        app.include_router(cell_parts["router"], prefix=CELL_PREFIX)  # inside the guard: same token rules
        app.state.cell = cell_parts["session"]
    study_parts = None
    if study is not None:
        from vaplan.web.studyview import STUDY_PREFIX, study_setup

        study_parts = study_setup(study, cell_router=cell_parts is None)
        app.include_router(study_parts["router"], prefix=STUDY_PREFIX)  # inside the guard: same token rules
        if study_parts["cell_router"] is not None:
            app.include_router(study_parts["cell_router"], prefix="/cell")
    if ros1:
        from vaplan.web import rosview

        app.include_router(rosview.router(), prefix=rosview.ROS_PREFIX)  # inside the guard: same token rules
    for routes in (task_routes, run_routes, data_routes, ws_routes):
        app.include_router(routes.router)
    return study_parts


def _loopback_names(host: str) -> frozenset[str] | None:
    from vaplan.web.security import is_loopback

    if is_loopback(host):
        return frozenset({"127.0.0.1", "localhost", "::1", host.strip("[]").lower()})
    return None


def start_in_thread(app, *, host: str = "127.0.0.1", port: int = 0, token: str | None = None):
    """Run ``app`` with uvicorn in a daemon thread, for tests and benchmarks.

    Parameters
    ----------
    app : ASGI application
        The app (:func:`create_app`).
    host : str, default "127.0.0.1"
        The address to listen on (bind rules of :func:`check_bind`).
    port : int, default 0
        The port; 0 picks a free one.
    token : str or None, default None
        The app's access token (for the bind check).

    Returns
    -------
    server : uvicorn.Server
        The running server; ``server.should_exit = True`` stops it.
    base_url : str
        ``http://host:port``, once it is listening.

    Raises
    ------
    vaplan.errors.InputError
        When the server does not start within 20 s.
    """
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
    """Check the bind rules, build the app and serve it until interrupted (``vaplan serve``).

    Parameters
    ----------
    host : str, default "127.0.0.1"
        The address to listen on; a non-loopback one needs ``token`` (:func:`check_bind`).
    port : int, default 8000
        The port.
    token : str or None, default None
        The access token every HTTP and WebSocket call must present.
    tasks : sequence of path-like, default ()
        Task files to offer.
    store : str or None, default None
        The trial store runs are recorded into.
    demo : bool, default False
        Run against a simulated robot.
    print_fn : callable, default print
        Where the startup line goes.
    **options
        Passed to :func:`create_app`.

    Returns
    -------
    None

    Raises
    ------
    vaplan.errors.InputError
        When the bind rules refuse ``host`` / ``token``.
    """
    uvicorn = require("uvicorn", "web")
    check_bind(host, token)
    sock = listen(host, port)  # before the app is built: a port in use is one line, and costs nothing
    try:
        app = create_app(tasks=tasks, store=store, token=token, demo=demo,
                         allowed_hosts=_loopback_names(host), **options)
    except BaseException:
        sock.close()
        raise
    h = f"[{host}]" if ":" in host else host
    print_fn(f"vaplan console on http://{h}:{sock.getsockname()[1]}/" + (" (token required)" if token else "")
             + (" -- demo: simulated robot" if demo else "")
             + (f" -- study page: http://{h}:{sock.getsockname()[1]}/study/" if options.get("study") else ""))
    config = uvicorn.Config(app, host=host, port=port, log_level="warning", ws_max_size=MAX_JSON,
                            lifespan="on", access_log=False)
    uvicorn.Server(config).run(sockets=[sock])


def listen(host: str, port: int):
    """A listening TCP socket on ``host:port`` (0: a free port), or one line saying why not (the
    port is in use, the address is not this machine's, ...)."""
    import socket

    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    try:
        return socket.create_server((host.strip("[]"), port), family=family, backlog=2048)
    except OSError as exc:
        why = os.strerror(exc.errno) if exc.errno else str(exc)
        hint = "; stop the other server or choose another --port" if exc.errno == errno.EADDRINUSE else ""
        raise InputError(f"cannot listen: {why.lower()}{hint}", place=f"{host}:{port}") from None
