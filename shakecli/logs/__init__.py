"""The ``logs`` wing: readers of measured files, above :mod:`shakecli.metrics` (whose column
reader, sample checks and H1 estimator they use) and below the case, which validates a case's
logs with them. :mod:`shakecli.logs.measured`: the ``[[measured]]`` logs (FRF tables and raw
time logs, step and sine logs)."""
