"""Prometheus metrics with bounded labels, exposed with ``prometheus_client`` (a registry per app).

Every label takes a bounded set of values, whatever a client sends: the method is one of :data:`METHODS`
or ``other``; the route is the path template of the app's route that matches (``/v1/relight``,
``/static``), or ``other``; the status is the one the app answered. A request is counted once it has
been routed and answered, unauthenticated ones included (the route table, not the raw path, names it).
"""

from __future__ import annotations

import time

from prometheus_client import (
    CONTENT_TYPE_LATEST,
    CollectorRegistry,
    Counter,
    Gauge,
    Histogram,
    disable_created_metrics,
    generate_latest,
)
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily
from starlette.routing import Match

BUCKETS = (0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0, 120.0)
#: HTTP methods labelled as themselves; any other token is "other".
METHODS = frozenset({"GET", "HEAD", "POST", "PUT", "DELETE", "PATCH", "OPTIONS"})
OTHER = "other"
CONTENT_TYPE = CONTENT_TYPE_LATEST


def app_routes(scope):
    """The app's routes, those of included routers among them (FastAPI wraps an included router in one
    object that matches for all its routes and names none)."""

    def walk(routes):
        for route in routes:
            inner = getattr(route, "original_router", None)
            if inner is not None:
                yield from walk(getattr(inner, "routes", ()))
            else:
                yield route

    yield from walk(getattr(getattr(scope.get("app"), "router", None), "routes", ()))


def route_label(scope) -> str:
    """The path template of the route that serves ``scope`` (also one refused before routing), else other."""
    route = scope.get("route")
    if route is not None and getattr(route, "path", None):
        return route.path
    for candidate in app_routes(scope):
        try:
            match, _ = candidate.matches(scope)
        except Exception:  # a route that cannot judge this scope does not name it
            continue
        if match is not Match.NONE:
            return getattr(candidate, "path", None) or OTHER
    return OTHER


class _PoolCollector:
    """The workers' state, read when scraped."""

    GAUGES = (
        ("relight_workers", "Worker processes alive.", "alive"),
        ("relight_jobs_running", "Image jobs running in workers.", "running"),
        ("relight_jobs_admitted", "Requests with their body in, running or queued.", "admitted"),
        ("relight_requests_held", "Requests holding a place, from their first byte to their answer.", "held"),
    )
    COUNTERS = (
        ("relight_worker_restarts", "Workers started to replace others (dead, past their time, hung).", "restarts"),
        ("relight_workers_unhealthy", "Workers found stopped, or idle and silent, and killed.", "unhealthy"),
        ("relight_jobs_cancelled", "Running jobs asked to stop (their client went away); workers kept.", "cancelled"),
    )

    def __init__(self, metrics: Metrics):
        self.metrics = metrics

    def collect(self):
        pool = self.metrics.pool
        if pool is None:
            return
        for family, table in ((GaugeMetricFamily, self.GAUGES), (CounterMetricFamily, self.COUNTERS)):
            for name, help_text, attribute in table:
                value = getattr(pool, attribute)
                yield family(name, help_text, value=float(value() if callable(value) else value))


class Metrics:
    """The service's metrics; :meth:`render` is the exposition text."""

    def __init__(self):
        disable_created_metrics()  # no *_created series: half the text, nothing a scraper needs
        self.registry = CollectorRegistry()
        r = self.registry
        self.requests = Counter(
            "relight_http_requests",
            "HTTP requests by method, route and status.",
            ["method", "route", "status"],
            registry=r,
        )
        self.latency = Histogram(
            "relight_http_request_duration_seconds",
            "Request latency, to the last byte sent.",
            ["route"],
            buckets=BUCKETS,
            registry=r,
        )
        self.in_flight = Gauge("relight_http_requests_in_flight", "Requests being answered now.", registry=r)
        self.rejections = Counter(
            "relight_rejections", "Requests and connections refused by a limit, by reason.", ["reason"], registry=r
        )
        self.pool = None  # the Workers, once started
        r.register(_PoolCollector(self))

    def observe(self, method: str, route: str, status: int, seconds: float) -> None:
        method = method if method in METHODS else OTHER
        self.requests.labels(method, route, str(status)).inc()
        self.latency.labels(route).observe(seconds)

    def reject(self, reason: str) -> None:
        self.rejections.labels(reason).inc()

    def render(self) -> bytes:
        return generate_latest(self.registry)


class MetricsMiddleware:
    """Pure ASGI: counts every HTTP request by method, route and final status, timed to the last byte."""

    def __init__(self, app, metrics: Metrics):
        self.app = app
        self.metrics = metrics

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        start = time.perf_counter()
        status = {"code": 500}
        self.metrics.in_flight.inc()

        async def send_wrapper(message):
            if message["type"] == "http.response.start":
                status["code"] = message["status"]
            await send(message)

        try:
            await self.app(scope, receive, send_wrapper)
        finally:
            self.metrics.in_flight.dec()
            self.metrics.observe(
                scope.get("method", ""), route_label(scope), status["code"], time.perf_counter() - start
            )
