"""Notch filters: design and tracking (design.py) and their compiled kernels (kernels.py)."""
