"""A fair share of the service per client (its API key, else its address: :func:`relight_server.access.current_client`).

Three things a client could otherwise take from the others, each bounded per client (429 with Retry-After
beyond, while the others are still served):

- upload places: at most ``client_uploads`` of the ``uploads`` places (a slow upload holds one);
- job places: at most ``client_jobs`` of the ``jobs + queue`` places (running or queued);
- CPU seconds: a bucket of ``client_cpu_s`` worker CPU seconds per client, refilled at ``client_cpu_share``
  of the workers' CPU seconds per second; a client whose bucket is empty waits until it has refilled.

And the workers' turns go round the clients (:meth:`FairShare.turn`): when a worker frees, the next
client in turn gets it, not the one that queued the most jobs first.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections import OrderedDict, deque

from .limits import Limits
from .problems import Problem


class _Client:
    __slots__ = ("admitted", "debt", "held", "updated")

    def __init__(self):
        self.held = 0  # upload places
        self.admitted = 0  # job places (queued or running)
        self.debt = 0.0  # CPU seconds spent and not yet refilled
        self.updated = time.monotonic()


class FairShare:
    """The per-client counts and the round of turns; ``cpu_rate``: the CPU seconds per second that refill
    a client's bucket."""

    def __init__(self, limits: Limits, turns: int, cpu_rate: float):
        self.limits = limits
        self.cpu_rate = max(1e-6, cpu_rate)
        self.free = turns  # workers without a job
        self.refused = 0  # requests refused for a client's share
        self._clients: dict[str, _Client] = {}
        self._waiting: OrderedDict[str, deque] = OrderedDict()  # client -> futures waiting for a turn, in turn

    def _client(self, name: str) -> _Client:
        client = self._clients.get(name)
        if client is None:
            if len(self._clients) > 4 * self.limits.uploads:
                self._forget_idle()
            client = self._clients[name] = _Client()
        now = time.monotonic()
        client.debt = max(0.0, client.debt - (now - client.updated) * self.cpu_rate)
        client.updated = now
        return client

    def _forget_idle(self) -> None:
        now = time.monotonic()
        for name, c in list(self._clients.items()):
            if not c.held and not c.admitted and c.debt <= (now - c.updated) * self.cpu_rate:
                del self._clients[name]

    def _refuse(self, detail: str, retry_s: float) -> Problem:
        self.refused += 1
        retry = max(1, math.ceil(retry_s))
        return Problem("too-many-requests", f"{detail}; retry after {retry} s", headers={"Retry-After": str(retry)})

    # places

    def hold(self, name: str) -> None:
        """Take one of the client's upload places, or 429; its CPU bucket must not be empty."""
        client = self._client(name)
        limits = self.limits
        if client.held >= limits.client_uploads:
            raise self._refuse(
                f"this client has {client.held} requests uploading, queued or running (its share is "
                f"{limits.client_uploads} of {limits.uploads})",
                limits.retry_after_s,
            )
        if client.debt > limits.client_cpu_s:
            over = client.debt - limits.client_cpu_s
            raise self._refuse(
                f"this client has spent its share of the workers' time ({limits.client_cpu_s:g} CPU seconds, "
                f"refilled at {self.cpu_rate:.2g} per second)",
                over / self.cpu_rate,
            )
        client.held += 1

    def release(self, name: str) -> None:
        self._client(name).held -= 1

    def admit(self, name: str) -> None:
        """Take one of the client's job places, or 429."""
        client = self._client(name)
        if client.admitted >= self.limits.client_jobs:
            raise self._refuse(
                f"this client has {client.admitted} jobs running or queued (its share is {self.limits.client_jobs} "
                f"of {self.limits.jobs + self.limits.queue})",
                self.limits.retry_after_s,
            )
        client.admitted += 1

    def done(self, name: str, cpu_s: float) -> None:
        """A job of the client ended after ``cpu_s`` CPU seconds."""
        client = self._client(name)
        client.admitted -= 1
        client.debt += max(0.0, cpu_s)

    # turns

    async def turn(self, name: str, timeout: float) -> None:
        """Wait for a worker, the clients in turn; ``asyncio.TimeoutError`` after ``timeout``."""
        if self.free > 0 and not self._waiting:
            self.free -= 1
            return
        future = asyncio.get_running_loop().create_future()
        self._waiting.setdefault(name, deque()).append(future)
        try:
            await asyncio.wait_for(asyncio.shield(future), timeout)
        except BaseException:
            if future.done() and not future.cancelled():  # given a turn as it gave up: pass it on
                self.end_turn()
            else:
                future.cancel()
                queue = self._waiting.get(name)
                if queue is not None and future in queue:
                    queue.remove(future)
                    if not queue:
                        del self._waiting[name]
            raise

    def end_turn(self) -> None:
        """A worker is free: the next client in turn gets it."""
        while self._waiting:
            name, queue = next(iter(self._waiting.items()))
            future = queue.popleft()
            if queue:
                self._waiting.move_to_end(name)  # its next job waits for the others' turns
            else:
                del self._waiting[name]
            if not future.done():
                future.set_result(None)
                return
        self.free += 1

    @property
    def waiting(self) -> int:
        return sum(len(q) for q in self._waiting.values())
