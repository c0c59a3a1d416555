"""The Study page's routes (:mod:`vaplan.web.studyview`): the page and its JSON API, mounted under
``/study`` inside the console's guard (same token rules as every route)."""


from typing import Any

__all__ = ["router", "MAX_BODY"]

#: Largest request body (bytes): a sign-in, a questionnaire's answers.
MAX_BODY = 16384


def router(desk) -> Any:
    """A FastAPI ``APIRouter``: ``GET /`` (the page), ``GET /api/state``, ``POST /api/signin``,
    ``/api/start``, ``/api/manual``, ``/api/answer`` and ``/api/stop``.

    Parameters
    ----------
    desk : vaplan.web.studyview.StudyDesk
        The study's server state.

    Returns
    -------
    fastapi.APIRouter
    """
    from fastapi import APIRouter, HTTPException, Request
    from fastapi.responses import HTMLResponse

    from vaplan.errors import InputError
    from vaplan.web._http import STATIC, TooLarge, body_of, parse_json

    r = APIRouter()
    html = (STATIC / "study.html").read_text(encoding="utf-8")

    async def body(request: Request, place: str) -> dict:
        try:
            doc = parse_json(await body_of(request, MAX_BODY), place=place)
        except TooLarge as exc:
            raise HTTPException(413, str(exc)) from None
        if not isinstance(doc, dict):
            raise InputError("expected a JSON object", place=place)
        return doc

    @r.get("/", response_class=HTMLResponse)
    async def page():
        return html

    @r.get("/api/state")
    def state():
        return desk.state()

    @r.post("/api/signin")
    async def signin(request: Request):
        doc = await body(request, "signin")
        op, consent = doc.get("operator"), doc.get("consent", False)
        if not isinstance(op, str) or not isinstance(consent, bool):
            raise InputError("expected {operator: id, consent: true|false}", place="signin")
        desk.sign_in(op, consent)
        return desk.state()

    @r.post("/api/start")
    def start():
        return {"started": desk.start()}

    @r.post("/api/manual")
    async def manual(request: Request):
        doc = await body(request, "manual")
        to = doc.get("to")
        desk.answer_manual(str(doc.get("result")), to if isinstance(to, str) else None)
        return {"ok": True}

    @r.post("/api/answer")
    async def answer(request: Request):
        doc = await body(request, "answer")
        form, values = doc.get("form"), doc.get("values")
        if not isinstance(form, str) or not isinstance(values, dict):
            raise InputError("expected {form: name, values: {item: number}}", place="answer")
        desk.answer_form(form, values)
        return desk.state()

    @r.post("/api/stop")
    def stop():
        desk.stop()
        return {"ok": True}

    return r
