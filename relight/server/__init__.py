"""``relight serve``: a small HTTP relight service (FastAPI under uvicorn); see docs/server.md.

Only :mod:`relight.server.commands` and :mod:`relight.server.limits` are light; the app (FastAPI) and the
worker (OpenImageIO, numba) are imported when the server starts, never by ``import relight``.
"""
