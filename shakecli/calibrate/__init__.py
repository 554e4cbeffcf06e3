"""Model calibration (docs/calibrate.md): fit named case keys to measured logs (``[[measured]]``)
or to the case's ``[reference]`` figures. :mod:`~shakecli.calibrate.targets` evaluates the model
against a target, :mod:`~shakecli.calibrate.fit` runs the bounded least-squares fit and judges
the identifiability of the free keys, :mod:`~shakecli.calibrate.write` writes the fitted case."""
