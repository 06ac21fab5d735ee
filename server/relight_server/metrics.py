"""Prometheus metrics in the text exposition format (0.0.4), written by hand: no client library needed."""

from __future__ import annotations

import threading
import time
from collections import defaultdict

BUCKETS = (0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0, 120.0)
_ROUTES = {"/v1/relight", "/v1/ocio/export", "/v1/methods", "/v1/spaces", "/v1/illuminants", "/healthz", "/metrics"}


def _route(path: str) -> str:
    """A bounded label: the known routes, the docs, else "other" (no label per scanned URL)."""
    if path in _ROUTES:
        return path
    if path in ("/docs", "/openapi.json", "/redoc", "/docs/oauth2-redirect"):
        return "docs"
    return "other"


def _escape(value: str) -> str:
    return value.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")


class Metrics:
    def __init__(self):
        self._lock = threading.Lock()
        self.requests: dict = defaultdict(int)  # (method, route, status) -> count
        self.latency: dict = {}  # route -> [bucket counts..., +Inf], sum, count
        self.rejections: dict = defaultdict(int)  # reason -> count
        self.in_flight = 0
        self.pool = None

    def observe(self, method: str, path: str, status: int, seconds: float) -> None:
        route = _route(path)
        with self._lock:
            self.requests[(method, route, str(status))] += 1
            counts, total = self.latency.setdefault(route, ([0] * (len(BUCKETS) + 1), [0.0]))
            for i, edge in enumerate(BUCKETS):
                if seconds <= edge:
                    counts[i] += 1
            counts[-1] += 1
            total[0] += seconds

    def reject(self, reason: str) -> None:
        with self._lock:
            self.rejections[reason] += 1

    def render(self) -> str:
        lines = []
        with self._lock:
            lines += [
                "# HELP relight_http_requests_total HTTP requests by method, route and status.",
                "# TYPE relight_http_requests_total counter",
            ]
            for (method, route, status), n in sorted(self.requests.items()):
                lines.append(
                    f'relight_http_requests_total{{method="{_escape(method)}",route="{route}",status="{status}"}} {n}'
                )
            lines += [
                "# HELP relight_http_request_duration_seconds Request latency, to the last byte sent.",
                "# TYPE relight_http_request_duration_seconds histogram",
            ]
            for route, (counts, total) in sorted(self.latency.items()):
                for edge, n in zip((*map(str, BUCKETS), "+Inf"), counts, strict=True):
                    lines.append(f'relight_http_request_duration_seconds_bucket{{route="{route}",le="{edge}"}} {n}')
                lines.append(f'relight_http_request_duration_seconds_sum{{route="{route}"}} {total[0]:.6f}')
                lines.append(f'relight_http_request_duration_seconds_count{{route="{route}"}} {counts[-1]}')
            lines += [
                "# HELP relight_http_requests_in_flight Requests being answered now.",
                "# TYPE relight_http_requests_in_flight gauge",
                f"relight_http_requests_in_flight {self.in_flight}",
            ]
            lines += [
                "# HELP relight_rejections_total Requests refused by a limit, by reason.",
                "# TYPE relight_rejections_total counter",
            ]
            for reason, n in sorted(self.rejections.items()):
                lines.append(f'relight_rejections_total{{reason="{reason}"}} {n}')
        pool = self.pool
        if pool is not None:
            lines += [
                "# HELP relight_workers Worker processes alive.",
                "# TYPE relight_workers gauge",
                f"relight_workers {pool.alive()}",
                "# HELP relight_jobs_running Image jobs running in workers.",
                "# TYPE relight_jobs_running gauge",
                f"relight_jobs_running {pool.running}",
                "# HELP relight_jobs_admitted Requests running or queued.",
                "# TYPE relight_jobs_admitted gauge",
                f"relight_jobs_admitted {pool.admitted}",
                "# HELP relight_worker_restarts_total Workers replaced after dying or running past the limit.",
                "# TYPE relight_worker_restarts_total counter",
                f"relight_worker_restarts_total {pool.restarts}",
            ]
        return "\n".join(lines) + "\n"


class MetricsMiddleware:
    """Pure ASGI: counts every HTTP request by its final status and times it to the last body byte."""

    def __init__(self, app, metrics: Metrics):
        self.app = app
        self.metrics = metrics

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        start = time.perf_counter()
        status = {"code": 500}
        m = self.metrics
        with m._lock:
            m.in_flight += 1

        async def send_wrapper(message):
            if message["type"] == "http.response.start":
                status["code"] = message["status"]
            await send(message)

        try:
            await self.app(scope, receive, send_wrapper)
        finally:
            with m._lock:
                m.in_flight -= 1
            m.observe(scope.get("method", ""), scope.get("path", ""), status["code"], time.perf_counter() - start)
