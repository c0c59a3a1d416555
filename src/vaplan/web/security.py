"""Access rules of the console: loopback by default, a bearer token otherwise.

- :func:`check_bind` refuses a non-loopback host unless a token is set; :func:`check_token`
  refuses at start-up a token no HTTP request could carry (surrounding spaces, control characters,
  characters outside Latin-1).
- With a token, every HTTP request must carry it in a header, ``Authorization: Bearer <token>``
  or ``X-Vaplan-Token: <token>`` (never a cookie, never the query string), compared in constant
  time (:func:`hmac.compare_digest`).
- WebSocket: a browser cannot set headers on the handshake, so the token travels in the
  ``Sec-WebSocket-Protocol`` header as the subprotocol ``vaplan.bearer.<base64url(token)>``
  (offered next to the plain ``vaplan`` subprotocol, which the server selects -- the token is
  never echoed back). Non-browser clients may use the two HTTP headers instead.
"""

from __future__ import annotations

import base64
import binascii
import hmac
import ipaddress
import socket
from collections.abc import Mapping
from typing import cast

from vaplan.errors import InputError

__all__ = [
    "SUBPROTOCOL", "TOKEN_PREFIX", "check_bind", "check_token", "is_loopback", "token_from_headers",
    "token_from_subprotocols", "encode_subprotocol", "token_ok", "host_allowed",
]

#: The subprotocol the server selects.
SUBPROTOCOL = "vaplan"
#: Prefix of the subprotocol carrying the token.
TOKEN_PREFIX = "vaplan.bearer."


def is_loopback(host: str) -> bool:
    """Whether ``host`` is a loopback address.

    Parameters
    ----------
    host : str
        A host name or address.

    Returns
    -------
    bool
        ``True`` for ``localhost``, ``127.0.0.0/8`` and ``::1`` (names resolved, all results
        loopback).

    Examples
    --------
    >>> from vaplan.web.security import is_loopback
    >>> is_loopback("127.0.0.1"), is_loopback("::1"), is_loopback("10.0.0.1")
    (True, True, False)
    """
    h = host.strip().strip("[]")
    if h.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(h).is_loopback
    except ValueError:
        pass
    try:
        infos = socket.getaddrinfo(h, None)
    except OSError:
        return False
    addrs = {cast(str, i[4][0]) for i in infos}
    return bool(addrs) and all(ipaddress.ip_address(a.split("%")[0]).is_loopback for a in addrs)


def check_token(token: str | None) -> None:
    """Refuse a token that no HTTP client could present: empty, with leading or trailing
    whitespace (header values are trimmed), with control characters, or with characters outside
    Latin-1 (header bytes are Latin-1)."""
    if token is None:
        return
    if not token.strip():
        raise InputError("the token must not be empty", place="--token")
    if token != token.strip():
        raise InputError("the token has leading or trailing whitespace, which HTTP strips from header "
                         "values, so no request could ever match it", place="--token")
    bad = next((c for c in token if ord(c) > 0xFF), None)
    if bad is not None:
        raise InputError(f"the token contains {bad!r} (U+{ord(bad):04X}), outside Latin-1: an HTTP header "
                         "cannot carry it, so no request could ever match", place="--token")
    ctrl = next((c for c in token if ord(c) < 0x20 or 0x7F <= ord(c) < 0xA0), None)
    if ctrl is not None:
        raise InputError(f"the token contains the control character U+{ord(ctrl):04X}, which an HTTP header "
                         "cannot carry", place="--token")


def check_bind(host: str, token: str | None) -> None:
    """Check that serving on ``host`` with ``token`` is allowed.

    Parameters
    ----------
    host : str
        The address to listen on.
    token : str or None
        The access token, if any.

    Returns
    -------
    None

    Raises
    ------
    vaplan.errors.InputError
        When ``host`` is not loopback and no token protects it, or when the token could never
        match (:func:`check_token`).

    Examples
    --------
    >>> from vaplan.web.security import check_bind
    >>> check_bind("127.0.0.1", None)
    """
    check_token(token)
    if not is_loopback(host) and not token:
        raise InputError(f"refusing to listen on non-loopback host {host!r} without --token "
                         "(every HTTP and WebSocket call must then present it)", place="--host")


def token_ok(given: str | None, token: str | None) -> bool:
    """Constant-time comparison; ``True`` when no token is configured."""
    if token is None:
        return True
    if given is None:
        return False
    # the header's bytes (headers are decoded as Latin-1) against the token written in Latin-1, as
    # browsers send it, and in UTF-8, as curl or httpx send it; both comparisons always run
    try:
        raw = given.encode("latin-1")
    except UnicodeEncodeError:  # decoded from the WebSocket subprotocol (UTF-8 inside base64)
        raw = given.encode("utf-8", "surrogateescape")
    forms = [token.encode("utf-8", "surrogateescape")]
    try:
        forms.append(token.encode("latin-1"))
    except UnicodeEncodeError:
        forms.append(forms[0])
    return bool(sum(hmac.compare_digest(raw, f) for f in forms))


def token_from_headers(headers: Mapping[str, str]) -> str | None:
    """The token of ``Authorization: Bearer`` or ``X-Vaplan-Token`` (``None`` if neither)."""
    auth = headers.get("authorization")
    if auth:
        scheme, _, value = auth.partition(" ")
        if scheme.lower() == "bearer" and value.strip():
            return value.strip()
    x = headers.get("x-vaplan-token")
    return x.strip() if x else None


def encode_subprotocol(token: str) -> str:
    """The ``Sec-WebSocket-Protocol`` entry carrying ``token`` (base64url without padding).

    Parameters
    ----------
    token : str
        The access token.

    Returns
    -------
    str
        The subprotocol entry.
    """
    return TOKEN_PREFIX + base64.urlsafe_b64encode(token.encode()).decode().rstrip("=")


def token_from_subprotocols(header: str | None) -> str | None:
    """Decode the token from a ``Sec-WebSocket-Protocol`` header value (``None`` if absent/bad)."""
    for part in (header or "").split(","):
        p = part.strip()
        if p.startswith(TOKEN_PREFIX):
            raw = p[len(TOKEN_PREFIX):]
            try:
                return base64.urlsafe_b64decode(raw + "=" * (-len(raw) % 4)).decode()
            except (binascii.Error, UnicodeDecodeError, ValueError):
                return None
    return None


def host_allowed(host_header: str | None, allowed: frozenset[str] | None) -> bool:
    """DNS-rebinding guard: the ``Host`` header's name must be one of ``allowed`` (``None``: any)."""
    if allowed is None:
        return True
    if not host_header:
        return False
    h = host_header.strip().lower()
    if h.startswith("["):
        name = h[1:h.find("]")] if "]" in h else h
    else:
        name = h.rsplit(":", 1)[0] if h.count(":") == 1 else h
    return name in allowed
