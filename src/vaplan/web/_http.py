"""HTTP plumbing of the console: the access guard, bounded request bodies, the multipart parser.

- :class:`Guard` is pure ASGI (it covers HTTP and WebSocket alike): ``Host`` (DNS rebinding),
  ``Origin`` and ``Sec-Fetch-Site`` (cross-site requests, GET included: another site's page can
  neither read nor trigger any route, ``<img src>`` included; only a top-level navigation may come
  from elsewhere) and the token (header only, constant time, :mod:`vaplan.web.security`). An unauthenticated browser asking for ``/`` gets the token page
  (``static/token.html``), which keeps the token in the tab and sends it as a header.
- :func:`body_of` / :func:`json_of` read a request body up to a limit (413 past it), whatever the
  ``Content-Length`` claims, and optionally within a time allowance (a grace period plus the body's
  size at a minimum rate: 408 past it, so a client trickling bytes holds nothing for long);
  :func:`multipart_file` takes the file part of an upload.
- :func:`install_errors` maps :class:`~vaplan.errors.VaplanError` to a one-line JSON error
  (404 :class:`NotFound`, 413 :class:`TooLarge`, 400 :class:`BadRequest`, 408 :class:`Slow`,
  409 :class:`Conflict`, 429 :class:`Busy`, 422 otherwise), and every other error -- FastAPI's own
  request validation, unknown routes, wrong methods -- to the same ``{"error": "..."}`` form, the
  client's input echoed at most 40 characters long.
"""

from __future__ import annotations

import json
import math
import re
from importlib import resources
from typing import Any
from urllib.parse import urlsplit

from vaplan.errors import InputError, VaplanError, require
from vaplan.web.security import token_from_headers, token_from_subprotocols, token_ok

__all__ = ["DEFAULT_MAX_UPLOAD", "MAX_JSON", "STATIC", "NotFound", "TooLarge", "BadRequest", "Busy", "Slow", "Conflict",
           "Guard", "same_origin", "body_of", "json_of", "parse_json", "multipart_file", "safe_name", "install_errors",
           "console_of"]

#: Largest accepted task upload (bytes).
DEFAULT_MAX_UPLOAD = 2 * 1024 * 1024
#: Largest JSON request body (bytes); also the WebSocket message limit.
MAX_JSON = 1024 * 1024
#: The console's static files (page, script, style, token page).
STATIC = resources.files("vaplan.web") / "static"
_NAME_RE = re.compile(r"[^A-Za-z0-9._ -]+")


class NotFound(VaplanError):
    """No such task / action / store (HTTP 404)."""


class TooLarge(VaplanError):
    """A request body over its limit (HTTP 413)."""


class BadRequest(InputError):
    """A malformed request parameter, e.g. a filter past the 64-bit range (HTTP 400)."""


class Busy(VaplanError):
    """Too many concurrent requests of one kind (HTTP 429)."""


class Slow(VaplanError):
    """A request body that did not arrive within its time allowance (HTTP 408)."""


class Conflict(VaplanError):
    """A request the current state refuses, e.g. a run started with no console to hold it (HTTP 409)."""


def console_of(conn) -> Any:
    """The :class:`vaplan.web.console.Console` of the app serving ``conn`` (a request or WebSocket)."""
    return conn.app.state.console


def safe_name(name: str | None) -> str:
    """A display label from a client-supplied file name: base name only, tame characters."""
    base = (name or "upload.yaml").replace("\\", "/").rsplit("/", 1)[-1]
    base = _NAME_RE.sub("_", base).strip(" .") or "upload.yaml"
    return base[:80]


#: HTTP status of each error class (the first match; any other VaplanError is 422).
_STATUS: tuple[tuple[type[VaplanError], int], ...] = (
    (NotFound, 404), (TooLarge, 413), (BadRequest, 400), (Slow, 408), (Conflict, 409), (Busy, 429))


def _status(exc: VaplanError) -> int:
    return next((status for cls, status in _STATUS if isinstance(exc, cls)), 422)


def error_body(exc: VaplanError) -> dict[str, Any]:
    """``{"error": <one line>}``, plus ``"problems"`` (a line each) when ``exc`` stands for several."""
    body: dict[str, Any] = {"error": str(exc)}
    if exc.count > 1:
        body["problems"] = exc.lines()[:-1]
    return body


def _validation_line(errors: list) -> str:
    """One line for FastAPI's request-validation errors: the first one, its input cut short."""
    from vaplan._checks import short

    if not errors:
        return "invalid request"
    e = errors[0]
    loc = ".".join(str(x) for x in e.get("loc", ()) if x not in ("query", "path", "body", "header"))
    got = f", got {short(e['input'])}" if "input" in e and e["input"] is not None else ""
    more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
    return f"{loc or 'request'}: {str(e.get('msg', 'invalid')).lower()}{got}{more}"


def install_errors(app) -> None:
    """One-line JSON errors for :class:`VaplanError` (404 / 413 / 400 / 408 / 409 / 429 / 422) and for
    everything FastAPI or Starlette would answer in their own format."""
    from fastapi.exceptions import RequestValidationError
    from fastapi.responses import JSONResponse
    from starlette.exceptions import HTTPException

    @app.exception_handler(VaplanError)
    async def _vaplan_error(request, exc):
        return JSONResponse(error_body(exc), status_code=_status(exc))

    @app.exception_handler(RequestValidationError)
    async def _invalid(request, exc):
        return JSONResponse({"error": _validation_line(exc.errors())}, status_code=400)

    @app.exception_handler(HTTPException)
    async def _http(request, exc):
        text = exc.detail if isinstance(exc.detail, str) else "request refused"
        return JSONResponse({"error": text.splitlines()[0][:500] if text else "request refused"},
                            status_code=exc.status_code, headers=getattr(exc, "headers", None))


async def body_of(request, limit: int, *, grace: float | None = None, min_rate: float | None = None) -> bytes:
    """The request body, refused (:class:`TooLarge`) past ``limit`` bytes, claimed or streamed.

    With ``grace`` (seconds) the whole body must arrive within ``grace`` plus its size (the
    ``Content-Length``, else ``limit``) at ``min_rate`` bytes per second, else :class:`Slow`.
    """
    import asyncio

    n = request.headers.get("content-length")
    expected = limit
    if n is not None:
        try:
            expected = int(n)
        except ValueError:
            raise InputError("bad Content-Length", place="request") from None
        if expected > limit:
            raise TooLarge(f"request body of {expected} bytes exceeds the limit of {limit} bytes")
    loop = asyncio.get_running_loop()
    until = None if grace is None else loop.time() + grace + (expected / min_rate if min_rate else 0.0)
    chunks, size = [], 0
    stream = request.stream().__aiter__()
    while True:
        try:
            if until is None:
                chunk = await stream.__anext__()
            else:
                chunk = await asyncio.wait_for(stream.__anext__(), max(until - loop.time(), 0.0))
        except StopAsyncIteration:
            break
        except TimeoutError:
            rate = f" at {min_rate / 1024:g} KiB/s" if min_rate else ""
            raise Slow(f"the request body did not arrive in time ({size} of {expected} bytes after "
                       f"{grace:g} s{' plus its size' + rate if rate else ''}); send it faster") from None
        size += len(chunk)
        if size > limit:
            raise TooLarge(f"request body exceeds the limit of {limit} bytes")
        chunks.append(chunk)
    return b"".join(chunks)


async def json_of(request, limit: int = MAX_JSON) -> dict[str, Any]:
    """The request body as a JSON object (``{}`` when empty)."""
    raw = await body_of(request, limit)
    if not raw:
        return {}
    doc = parse_json(raw, place="request")
    if not isinstance(doc, dict):
        raise InputError("the request body must be a JSON object", place="request")
    return doc


def _no_constant(name: str):
    raise ValueError(f"{name} is not a number (JSON has no NaN or Infinity)")


def _finite_float(text: str) -> float:
    v = float(text)
    if not math.isfinite(v):
        raise ValueError(f"{text[:40]} is past the floating-point range")
    return v


def parse_json(raw: bytes | str, *, place: str) -> Any:
    """JSON from a client: malformed text, ``NaN`` / ``Infinity`` (which Python's parser would
    take), numbers past the floating-point range or Python's digit limit and nesting too deep for
    the parser are one-line input errors (never a 500 or a dropped connection)."""
    try:
        return json.loads(raw, parse_constant=_no_constant, parse_float=_finite_float)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"not valid JSON: {str(exc)[:200]}", place=place) from None
    except RecursionError:
        raise InputError("not valid JSON: nested too deeply", place=place) from None
    except ValueError as exc:  # e.g. an integer of thousands of digits
        raise InputError(f"not valid JSON: {str(exc).split(';')[0][:200]}", place=place) from None


class Guard:
    """Token (header only, constant time), Host (DNS rebinding) and Origin (cross-site) checks."""

    def __init__(self, app, *, token: str | None, allowed_hosts: frozenset[str] | None) -> None:
        self.app = app
        self.token = token
        self.allowed_hosts = allowed_hosts
        self._loader: bytes | None = None

    def _token_page(self) -> bytes:
        if self._loader is None:
            self._loader = (STATIC / "token.html").read_bytes()
        return self._loader

    async def __call__(self, scope, receive, send):
        from vaplan.web.security import host_allowed

        kind = scope["type"]
        if kind not in ("http", "websocket"):
            return await self.app(scope, receive, send)
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope.get("headers", [])}
        problem = None
        if not host_allowed(headers.get("host"), self.allowed_hosts):
            problem = (403, "host not allowed")
        elif not same_origin(headers) or _from_another_site(scope, headers):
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
        if status == 401 and scope.get("method") == "GET" and path in ("/", "/index.html", "/study/") \
                and "text/html" in headers.get("accept", ""):
            body, ctype = self._token_page(), b"text/html; charset=utf-8"
        else:
            body, ctype = json.dumps({"error": text}).encode(), b"application/json"
        hdrs = [(b"content-type", ctype), (b"content-length", str(len(body)).encode()),
                (b"cache-control", b"no-store")]
        if status == 401:
            hdrs.append((b"www-authenticate", b'Bearer realm="vaplan"'))
        await send({"type": "http.response.start", "status": status, "headers": hdrs})
        await send({"type": "http.response.body", "body": body})


def _from_another_site(scope, headers: dict[str, str]) -> bool:
    """Whether a browser says the request comes from another site's page (``Sec-Fetch-Site``
    ``cross-site`` or ``same-site``: another port of the same host is another site's page too),
    other than a top-level navigation to a page."""
    site = headers.get("sec-fetch-site")
    if site not in ("cross-site", "same-site"):
        return False  # same-origin, none (typed, bookmarked), or a client that is not a browser
    return not (scope.get("method") in ("GET", "HEAD") and headers.get("sec-fetch-mode") == "navigate"
                and headers.get("sec-fetch-dest", "document") == "document")


def same_origin(headers: dict[str, str]) -> bool:
    """Whether a request's ``Origin`` (if any) names the host it was sent to."""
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


def multipart_file(raw: bytes, ctype: str) -> tuple[str | None, bytes]:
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
