"""Passivity: Theorem 1's F(θ) and its certificate on all of [0, π].

- ``hermitian``: F(θ) of an FIR part on FFT grids and by direct sums, its smallest eigenvalue.
- ``spectral``: where λ_min F dips between grid angles, and how far it can fall there.
- ``certificate``: ``certify(H, Gamma, grid)`` -> ``Certificate``.
- ``controller_certificate``: the one passivity check of a ``ControllerSpec``.
"""
