"""The console's live push: :class:`Hub` fans JSON messages out to every connected console (every
tab sees the same state), and :class:`RunBoard` is the Run page's state and log it publishes (the
snapshot a reconnecting tab restores)."""

from __future__ import annotations

import asyncio
import itertools
import threading
import time
from collections import deque
from typing import Any

__all__ = ["Hub", "RunBoard", "MAX_LOG_TEXT"]

#: Longest log entry text kept and pushed (characters).
MAX_LOG_TEXT = 2000


class Hub:
    """Thread-safe fan-out of messages to connected consoles (one asyncio queue per client)."""

    def __init__(self, *, max_queue: int = 2000) -> None:
        self._clients: dict[int, tuple[asyncio.AbstractEventLoop, asyncio.Queue]] = {}
        self._ids = itertools.count(1)
        self._lock = threading.Lock()
        self.max_queue = max_queue

    def add(self, loop: asyncio.AbstractEventLoop) -> tuple[int, asyncio.Queue]:
        q: asyncio.Queue = asyncio.Queue(self.max_queue)
        with self._lock:
            cid = next(self._ids)
            self._clients[cid] = (loop, q)
        return cid, q

    def remove(self, cid: int) -> int:
        """Forget a client; returns how many remain."""
        with self._lock:
            self._clients.pop(cid, None)
            return len(self._clients)

    @property
    def count(self) -> int:
        with self._lock:
            return len(self._clients)

    def publish(self, msg: dict[str, Any]) -> None:
        with self._lock:
            clients = list(self._clients.values())
        for loop, q in clients:
            try:
                loop.call_soon_threadsafe(_put, q, msg)
            except RuntimeError:  # the client's loop is closed
                pass


def _put(q: asyncio.Queue, msg: dict) -> None:
    try:
        q.put_nowait(msg)
    except asyncio.QueueFull:  # a stalled client: drop the oldest, keep the newest
        try:
            q.get_nowait()
            q.put_nowait(msg)
        except (asyncio.QueueEmpty, asyncio.QueueFull):
            pass


class RunBoard:
    """The run state (a dict of the fields the Run page shows) and the recent log, published
    through ``hub``: :meth:`push` sends the whole state with a rising ``rev``, :meth:`log` one
    entry (its text cut once to :data:`MAX_LOG_TEXT`). ``lock`` (re-entrant) guards the state and
    whatever else the run's parts change together with it."""

    def __init__(self, hub: Hub, state: dict[str, Any], *, log_size: int = 300) -> None:
        self.hub = hub
        self.state = state
        self.lock = threading.RLock()
        self._entries: deque = deque(maxlen=log_size)
        self._seq = itertools.count(1)

    def snapshot(self) -> dict[str, Any]:
        """The whole run state plus the recent log (what a reconnecting tab restores); ``rev``
        increases with every change so a client can drop stale copies."""
        with self.lock:
            return dict(self.state, log=list(self._entries), clients=self.hub.count)

    def push(self, **changes: Any) -> None:
        """Apply ``changes`` to the state and publish it."""
        with self.lock:
            self.state.update(changes)
            self.state["rev"] = self.state.get("rev", 0) + 1
            msg = {"type": "state", "state": dict(self.state, clients=self.hub.count)}
        self.hub.publish(msg)

    def log(self, kind: str, text: str, **data: Any) -> None:
        """Keep and publish one log entry."""
        if len(text) > MAX_LOG_TEXT:  # cut once, here: the log keeps and broadcasts the short form
            text = text[:MAX_LOG_TEXT] + f"... ({len(text)} characters)"
        entry = {"seq": next(self._seq), "t": time.time(), "kind": kind, "text": text}
        if data:
            entry["data"] = data
        with self.lock:
            self._entries.append(entry)
        self.hub.publish({"type": "log", "entry": entry})
