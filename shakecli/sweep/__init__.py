"""Batch sweeps over any case key on a process pool or Dask: ``plan.py`` (what a swept key names,
``--vary`` values, the grid's points), ``journal.py`` (``journal.jsonl`` and the results table),
``sweep.py`` (the worker side, the backends, the output folder and :func:`run_sweep`; it
re-exports the names of the other two). The sweep page is :mod:`shakecli.report.sweep`."""
