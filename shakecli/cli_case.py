"""`shakecli validate`, `show`, `keys` (being built)."""


def register(app):
    return None
