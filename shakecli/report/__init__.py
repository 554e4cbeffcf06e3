"""The qualification report of ``shakecli run``: format-neutral content from results
(:mod:`shakecli.report.render`), figures from matplotlib's object API as SVG data URIs
(:mod:`shakecli.report.plots`), jinja2 templates (``templates/``), WeasyPrint for the PDF.

The report reads :class:`shakecli.results.CaseResults` and never runs a simulation.
"""
from shakecli.report.render import render_index, render_report

__all__ = ["render_report", "render_index"]
