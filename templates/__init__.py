"""The report templates of shakecli (jinja2, autoescape on) and their stylesheet.

This folder is installed as the package ``shakecli.templates``; ``shakecli run --templates DIR``
and ``shakecli sweep --templates DIR`` use a file of ``DIR`` instead of the one of the same name
here (docs/templates.md).
"""
