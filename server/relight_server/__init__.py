"""relight-server: the HTTP service of relight (FastAPI under uvicorn); see docs/server.md.

- :mod:`.cli`: the command (``relight-server``, ``relight serve``, ``python -m relight_server``);
- :mod:`.limits`: the limits, from flags, ``RELIGHT_SERVER_*`` variables or defaults;
- :mod:`.app`: the endpoints; :mod:`.uploads`: streamed, size- and magic-checked uploads;
- :mod:`.problems`: RFC 9457 problem documents, one type per error type of :mod:`relight.errors`;
- :mod:`.workers`: admission control, deadlines and the workers' health over :class:`relight.batch.pool.WorkerPool`;
- :mod:`.jobs`: what runs in the workers (header checks, the relight of one file, the OCIO export);
- :mod:`.connections`: the HTTP connections under the app (uvicorn's h11 protocol with header timeout,
  connection limit, early replies that close, problem documents), rate-limited logs, the client going away;
- :mod:`.access`: the Host, the origin and the API key, checked once, before routing; :mod:`.share`: a fair
  share per client (places, CPU seconds, turns); :mod:`.metrics`: Prometheus, bounded labels;
- :mod:`.query`: the relight request's query parameters, one FastAPI dependency built from
  :class:`relight.request.RelightRequest`; :mod:`.reduced`: previews decoded at reduced resolution;
  :mod:`.head`: HEAD for every GET route.

Only :mod:`.cli` and :mod:`.limits` are light; FastAPI, uvicorn, OpenImageIO and numba load when the
server starts. The service uses only relight's public modules.
"""
