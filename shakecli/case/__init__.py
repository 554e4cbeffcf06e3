"""The case file: TOML -> validated frozen dataclasses of SI floats (case.py), the one definition of
every key (schema.py), units at the file boundary (units.py) and the generated case-file reference
(reference.py)."""
