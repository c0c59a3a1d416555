"""Access rules of the console: loopback by default, a bearer token otherwise.

- :func:`check_bind` refuses a non-loopback host unless a token is set.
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

from vaplan.errors import InputError

__all__ = [
    "SUBPROTOCOL", "TOKEN_PREFIX", "check_bind", "is_loopback", "token_from_headers",
    "token_from_subprotocols", "encode_subprotocol", "token_ok", "host_allowed",
]

#: The subprotocol the server selects.
SUBPROTOCOL = "vaplan"
#: Prefix of the subprotocol carrying the token.
TOKEN_PREFIX = "vaplan.bearer."


def is_loopback(host: str) -> bool:
    """``True`` for ``localhost``, ``127.0.0.0/8`` and ``::1`` (names resolved, all results loopback)."""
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
    addrs = {i[4][0] for i in infos}
    return bool(addrs) and all(ipaddress.ip_address(a.split("%")[0]).is_loopback for a in addrs)


def check_bind(host: str, token: str | None) -> None:
    """Raise :class:`InputError` when ``host`` is not loopback and no token protects it."""
    if token is not None and not token.strip():
        raise InputError("the token must not be empty", place="--token")
    if not is_loopback(host) and not token:
        raise InputError(f"refusing to listen on non-loopback host {host!r} without --token "
                         "(every HTTP and WebSocket call must then present it)", place="--host")


def token_ok(given: str | None, token: str | None) -> bool:
    """Constant-time comparison; ``True`` when no token is configured."""
    if token is None:
        return True
    if given is None:
        return False
    return hmac.compare_digest(given.encode("utf-8", "surrogateescape"), token.encode("utf-8", "surrogateescape"))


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
    """The ``Sec-WebSocket-Protocol`` entry carrying ``token`` (base64url without padding)."""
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
