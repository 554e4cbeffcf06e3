"""The time domain: the compiled closed loop (engine.py, kernels.py) and the table vibration the
valve feels (vibration.py)."""
