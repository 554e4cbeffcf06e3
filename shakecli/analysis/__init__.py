"""Analyses of a case: frequency, step and sine (analyses.py), the exact frequency figures
(exact_frequency.py), the table envelope (envelope.py), the virtual valve bench (valve_bench.py)
and the acceptance criteria (criteria.py)."""
