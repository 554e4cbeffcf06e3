"""Batch sweeps over any case key on a process pool or Dask (sweep.py); the sweep page is
shakecli.report.sweep."""
