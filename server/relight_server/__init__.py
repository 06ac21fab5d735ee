"""relight-server: the HTTP service of relight (FastAPI under uvicorn); see docs/server.md.

- :mod:`.cli`: the command (``relight-server``, ``relight serve``, ``python -m relight_server``);
- :mod:`.limits`: the limits, from flags, ``RELIGHT_SERVER_*`` variables or defaults;
- :mod:`.app`: the endpoints; :mod:`.uploads`: streamed, size- and magic-checked uploads;
- :mod:`.problems`: RFC 9457 problem documents, one type per error type of :mod:`relight.errors`;
- :mod:`.workers`: admission control and deadlines over :class:`relight.pool.WorkerPool`;
- :mod:`.jobs`: what runs in the workers (header checks, the relight of one file, the OCIO export);
- :mod:`.metrics`: Prometheus text.

Only :mod:`.cli` and :mod:`.limits` are light; FastAPI, uvicorn, OpenImageIO and numba load when the
server starts. The service uses only relight's public modules.
"""
