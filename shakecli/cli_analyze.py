"""`shakecli analyze` (placeholder until the metrics module lands)."""


def register(app):
    return None
