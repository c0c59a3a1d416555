"""A cell's teleop widget over HTTP: the page (``GET /``), the HUD state (``GET /state``: advances the
simulation by the wall time since the last call, at most 0.25 s) and commands (``POST /command``) of
one live teleop session -- the picking cell's :class:`vaplan.sim.cell.teleop.TeleopCell` or the
disinfection cell's :class:`vaplan.sim.disinfection.teleop.TeleopDoor`, both :class:`TeleopSession`.

Mount :func:`router` into any FastAPI app -- the console does, under ``/cell`` inside its token
guard (``app.include_router(router(session), prefix="/cell")``); :func:`create_app` is a
stand-alone app for it.
"""

import asyncio
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any, Protocol

from vaplan.errors import require

__all__ = ["router", "create_app", "page", "MAX_COMMAND", "TeleopSession"]

#: Largest ``POST /command`` body (bytes): a command is a few numbers.
MAX_COMMAND = 4096


class TeleopSession(Protocol):
    """What the router and the widget need of a live teleop session.

    ``hud()`` returns the widget's state: ``image`` (PNG data URL), ``width`` / ``height`` (image
    pixels), ``autonomous``, ``subtask``, ``mode``, ``distances`` (``left`` / ``center`` /
    ``right``, m or ``None``), ``verdict`` and ``controls`` -- what the widget binds: ``hold``
    (key -> ``[axis, sign]``: held keys are the stick's deflection), ``keys`` (key -> command
    body), ``pad`` (gamepad button i -> command body), ``click`` (``"point"``, ``"box"`` or
    ``None``), ``help``; optionally ``marks`` (overlay shapes in image pixels: ``point``,
    ``target``, ``box``, ``vline``) and ``readouts`` (text lines). ``command(**inputs, live=True)``
    takes the ``POST /command`` keys listed in ``inputs``; ``status()`` is its reply.
    """

    inputs: tuple[str, ...]

    def reset(self, seed: int) -> None: ...

    def tick(self) -> None: ...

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
        The live session; default a new picking-cell ``TeleopCell(**options)``.
    paused : callable, optional
        ``True`` while the executive holds: the session's simulated clock stops (``/state`` shows
        the HUD, marked ``held``, without advancing the physics) and ``/command`` answers 409, so
        time held never becomes a manual module's duration.
    """
    require("fastapi", "web")
    from fastapi import APIRouter, HTTPException, Request
    from fastapi.responses import HTMLResponse

    from vaplan.errors import InputError
    from vaplan.web._http import TooLarge, body_of, parse_json

    if session is None:
        from vaplan.sim.cell.teleop import TeleopCell

        session = TeleopCell(**options)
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
        def work():
            if held():
                return dict(sess.hud(), held=True)
            sess.tick()
            return sess.hud()

        return await in_sim_thread(work)

    @r.post("/command")
    async def command(request: Request):
        try:
            body = parse_json(await body_of(request, MAX_COMMAND), place="command")
        except (InputError, TooLarge) as exc:
            raise HTTPException(413 if isinstance(exc, TooLarge) else 400, str(exc)) from None
        if not isinstance(body, dict):
            raise HTTPException(400, "expected a JSON object")
        if held():
            raise HTTPException(409, "the robot holds: resume the run first")
        inputs = {k: body[k] for k in sess.inputs if body.get(k) is not None}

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

    app = FastAPI(title="vaplan cell teleop")
    rt = router(session, **options)
    app.include_router(rt)
    app.state.session = rt.session
    return app
