"""Signals: what drives the arm and how a run is scored.

- ``profiles``: step, sinusoid, sum of cosines, trapezoid, random steps.
- ``excitation``: the probe's broadband design (log-spaced harmonic lines, Schroeder phases).
- ``excited_band``: the band a record excites, from its lines or its input spectrum.
- ``metrics``: ``nrmse``, ``improvement_pct``, the single-bin DFT.
"""
