"""Database URLs as vaplan shows, hashes and checks them: one place that knows where a password hides.

A password may sit in a URL's user info (``postgresql://ana:s3cret@db/trials``) or in its query
(``?password=s3cret``, ``sslpassword=``, ``passfile=/path`` -- libpq's keyword parameters; any
parameter whose name contains ``pass`` counts). :func:`redact_url` replaces each with ``***``
wherever a URL is printed, put in an error message, or hashed (a journal's name must not change with
the password, nor reveal it). :func:`check_url` refuses a malformed URL with one line naming what is
wrong, before any driver sees it.
"""

from __future__ import annotations

import os
from urllib.parse import unquote, urlsplit

from vaplan.errors import InputError

__all__ = ["redact_url", "secrets_of", "check_url"]


def _secret_key(name: str) -> bool:
    return "pass" in name.lower()


def secrets_of(url: str | os.PathLike) -> set[str]:
    """The password-bearing parts of ``url`` (raw and percent-decoded), for scrubbing messages."""
    s = os.fspath(url)
    out: set[str] = set()
    if "://" not in s:
        return out
    try:
        parts = urlsplit(s)
        if parts.password:
            out |= {parts.password, unquote(parts.password)}
    except ValueError:  # malformed: whatever follows "user:" up to "@" is the password
        cred = s.split("://", 1)[1].split("/", 1)[0].rpartition("@")[0]
        if ":" in cred:
            pw = cred.split(":", 1)[1]
            out |= {pw, unquote(pw)}
    query = s.split("?", 1)[1] if "?" in s else ""
    for piece in query.split("&"):
        key, _, value = piece.partition("=")
        if value and _secret_key(unquote(key)):
            out |= {value, unquote(value.replace("+", " "))}
    return {x for x in out if x}


def redact_url(url: str | os.PathLike, text: str | None = None) -> str:
    """``url`` with every password-bearing part replaced by ``***`` -- or, given ``text``, ``text``
    with every occurrence of those parts (and of the full URL) replaced. Paths come back unchanged.

    >>> redact_url("postgresql://ana:s3cret@db:5432/trials")
    'postgresql://ana:***@db:5432/trials'
    >>> redact_url("postgresql://db/trials?user=ana&password=s3cret&sslmode=require")
    'postgresql://db/trials?user=ana&password=***&sslmode=require'
    """
    s = os.fspath(url)
    clean = s
    if "://" in s:
        head, _, rest = s.partition("://")
        netloc, slash, tail = rest.partition("/")
        if "@" in netloc:
            cred, _, host = netloc.rpartition("@")
            if ":" in cred:
                netloc = f"{cred.split(':', 1)[0]}:***@{host}"
        if "?" in tail:
            path, _, query = tail.partition("?")
            query, hash_, frag = query.partition("#")
            pieces = []
            for piece in query.split("&"):
                key, eq, value = piece.partition("=")
                pieces.append(f"{key}=***" if eq and value and _secret_key(unquote(key)) else piece)
            tail = f"{path}?{'&'.join(pieces)}{hash_}{frag}"
        clean = f"{head}://{netloc}{slash}{tail}"
    if text is None:
        return clean
    out = text.replace(s, clean)
    for secret in sorted(secrets_of(s), key=len, reverse=True):
        out = out.replace(secret, "***")
    return out


def check_url(url: str) -> None:
    """Refuse a malformed store URL with one line naming what is wrong (the password redacted): a
    port that is not a number in 1-65535, an unclosed ``[`` of an IPv6 host, no scheme name. A path
    (no ``://``) is a SQLite file and always passes; whether a driver exists for the scheme is the
    store's to say."""
    if "://" not in url:
        return
    shown = redact_url(url)
    if not url.split("://", 1)[0]:
        raise InputError("malformed store URL: no scheme before '://' (sqlite:///path or "
                         "postgresql://user@host/database)", source=shown)
    try:
        parts = urlsplit(url)
    except ValueError as exc:  # e.g. "Invalid IPv6 URL"
        raise InputError(f"malformed store URL: {str(exc).lower()} (an IPv6 host is written [::1])",
                         source=shown) from None
    try:
        _ = parts.port
    except ValueError:
        port = parts.netloc.rpartition("@")[2].rpartition(":")[2]
        raise InputError(f"malformed store URL: the port {port!r} is not a number in 1-65535",
                         source=shown) from None
