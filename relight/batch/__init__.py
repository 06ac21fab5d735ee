"""Many files: frame patterns, the resume manifest, the crash-tolerant pool, executors and progress.

- :mod:`relight.batch.frames`: patterns and ``--frames`` -> tasks;
- :mod:`relight.batch.runner`: the run and its summary (planned once, frames handed to an executor);
- :mod:`relight.batch.manifest`: checksums and resume; :mod:`relight.batch.executors`: where frames run;
- :mod:`relight.batch.pool`: the one worker pool (also the service's); :mod:`relight.batch.progress`.
"""
