"""A cell's teleop widget over HTTP: the page (``GET /``), the HUD state (``POST /state`` advances the
simulation by the wall time since the last call, at most 0.25 s, and returns it; ``GET /state`` only
reads it: no GET changes anything) and commands (``POST /command``: each input checked, a
non-finite or malformed one is a 400) of one live teleop session -- the picking cell's :class:`vaplan.sim.picking.pick_teleop.TeleopCell` or the
disinfection cell's :class:`vaplan.sim.disinfection.door_teleop.TeleopDoor`, both :class:`TeleopSession`.

Mount :func:`router` into any FastAPI app -- the console does, under ``/cell`` inside its token
guard (``app.include_router(router(session), prefix="/cell")``); :func:`create_app` is a
stand-alone app for it.
"""

import asyncio
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any, Protocol

from vaplan._checks import reject
from vaplan.errors import require

__all__ = ["router", "create_app", "page", "check_command", "MAX_COMMAND", "TeleopSession"]

#: Largest ``POST /command`` body (bytes): a command is a few numbers.
MAX_COMMAND = 4096
#: ``POST /command`` inputs that are lists of finite numbers: (fewest, most) entries.
NUMBERS = {"axes": (1, 3), "click": (2, 2), "box": (4, 4)}
#: ``POST /command`` inputs that are names (``button``, ``mode``, ``choice``): at most this long.
MAX_NAME = 64


def check_command(body: Any, inputs: tuple[str, ...]) -> dict[str, Any]:
    """The inputs of a ``POST /command`` body a session takes, checked (``ValueError`` naming the
    input otherwise): :data:`NUMBERS` lists of finite numbers, names as short text, ``reset`` an
    integer seed in [0, 2**32)."""
    import math

    if not isinstance(body, dict):
        raise ValueError("expected a JSON object")
    out: dict[str, Any] = {}
    for k in inputs:
        v = body.get(k)
        if v is None:
            continue
        if k in NUMBERS:
            lo, hi = NUMBERS[k]
            ok = (isinstance(v, list) and lo <= len(v) <= hi and all(
                isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x) for x in v))
            if not ok:
                n = f"{lo}" if lo == hi else f"{lo} to {hi}"
                reject(v, k, f"a list of {n} finite numbers", error=ValueError)
            out[k] = [float(x) for x in v]
        elif not isinstance(v, str) or len(v) > MAX_NAME:
            reject(v, k, f"a name of at most {MAX_NAME} characters", error=ValueError)
        else:
            out[k] = v
    if "reset" in body:
        seed = body["reset"]
        if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**32:
            reject(seed, "reset", "an integer seed in [0, 2**32)", error=ValueError)
    return out


class TeleopSession(Protocol):
    """What the router and the widget need of a live teleop session.

    ``hud()`` returns the widget's state: ``image`` (PNG data URL), ``width`` / ``height`` (image
    pixels), ``autonomous``, ``subtask``, ``mode``, ``distances`` (``left`` / ``center`` /
    ``right``, m or ``None``), ``verdict`` and ``controls`` -- what the widget binds: ``hold``
    (key -> ``[axis, sign]``: held keys are the stick's deflection), ``keys`` (key -> command
    body), ``pad`` (gamepad button i -> command body), ``click`` (``"point"``, ``"box"`` or
    ``None``), ``help``; optionally ``marks`` (overlay shapes in image pixels: ``point``,
    ``target``, ``box``, ``vline``) and ``readouts`` (text lines). ``command(**inputs, live=True)``
    takes the ``POST /command`` keys listed in ``inputs``; ``status()`` is its reply. ``tick()``
    simulates the wall time since its last call (``paused=True``: lets it pass unsimulated).
    """

    inputs: tuple[str, ...]

    def reset(self, seed: int) -> None: ...

    def tick(self, *, paused: bool = False) -> None: ...

    def hud(self, *, image: bool = True) -> dict[str, Any]: ...

    def command(self, *, live: bool = False, **inputs: Any) -> None: ...

    def status(self) -> dict[str, Any]: ...

    def cancel(self, reason: str = "stopped by operator") -> None: ...

    def clear_cancel(self) -> None: ...


def page() -> str:
    """The widget's HTML (``static/teleop.html``)."""
    from vaplan.web._http import STATIC

    return (STATIC / "teleop.html").read_text(encoding="utf-8")


def router(session: TeleopSession | None = None, *, paused: Callable[[], bool] | None = None, **options: Any):
    """A FastAPI ``APIRouter`` with the teleop widget (``/``), ``/state`` and ``/command``.

    Parameters
    ----------
    session : TeleopSession, optional
        The live session; default a new one of the cell ``options["cell"]`` (a name of
        :data:`vaplan.sim.CELLS`, default ``uncluttered``) with the rest of ``options``.
    paused : callable, optional
        ``True`` while the executive holds: the session's simulated clock stops (``POST /state``
        shows the HUD, with ``held`` true, without advancing the physics) and ``/command`` answers
        409, so time held never becomes a manual module's duration.
    """
    require("fastapi", "web")
    from fastapi import APIRouter, HTTPException, Request
    from fastapi.responses import HTMLResponse

    from vaplan.errors import InputError
    from vaplan.web._http import TooLarge, body_of, parse_json

    if session is None:
        from vaplan.sim.cells import cell_entry

        name = options.pop("cell", None) or options.pop("condition", "uncluttered")
        session = cell_entry(name).session(**options)
    sess = session
    html = page()
    r = APIRouter()
    sim_thread = ThreadPoolExecutor(max_workers=1, thread_name_prefix="vaplan-teleop")  # one GL context

    async def in_sim_thread(fn):
        return await asyncio.get_running_loop().run_in_executor(sim_thread, fn)

    @r.get("/", response_class=HTMLResponse)
    async def widget():
        return html

    def held() -> bool:
        return paused is not None and bool(paused())

    @r.get("/state")
    async def state():
        return dict(await in_sim_thread(sess.hud), held=held())

    @r.post("/state")
    async def advance():
        def work():
            paused = held()  # the clock stands still while the robot holds
            sess.tick(paused=paused)
            return dict(sess.hud(), held=paused)

        return await in_sim_thread(work)

    @r.post("/command")
    async def command(request: Request):
        try:
            body = parse_json(await body_of(request, MAX_COMMAND), place="command")
        except (InputError, TooLarge) as exc:
            raise HTTPException(413 if isinstance(exc, TooLarge) else 400, str(exc)) from None
        try:
            inputs = check_command(body, sess.inputs)
        except ValueError as exc:
            raise HTTPException(400, f"command: {exc}") from None
        if held():
            raise HTTPException(409, "the robot holds: resume the run first")

        def work():
            if "reset" in body:
                sess.reset(int(body["reset"]))
            sess.command(live=True, **inputs)
            return sess.status()

        try:
            return await in_sim_thread(work)
        except (TypeError, ValueError) as exc:
            raise HTTPException(400, str(exc)) from None

    r.session = sess  # type: ignore[attr-defined]
    return r


def create_app(session: TeleopSession | None = None, **options: Any):
    """A stand-alone FastAPI app serving :func:`router` at ``/``."""
    require("fastapi", "web")
    from fastapi import FastAPI

    from vaplan.web._http import install_errors

    app = FastAPI(title="vaplan cell teleop")
    install_errors(app)
    rt = router(session, **options)
    app.include_router(rt)
    app.state.session = rt.session
    return app
