"""Synthesis: the passive controllers fitted to the VRFT problem.

- ``passive_ifir``: ``synthesize_ifir(gram, options)``, Theorem 1's constrained fit.
- ``passive_pid``: ``synthesize_pid``, the passive VRFT PID.
- ``types``: ``SynthesisOptions``, ``SynthesisResult``, the stacked-θ layout.
- ``margin``: Theorem 1's margin as a matrix, F ⪰ E.
- ``qp`` and ``qp_layout``: the solver-independent QP and its backends; the QP's index maps.
- ``exchange``: the cutting-plane method through its small dual.
- ``interior_point`` and ``lmi_solver``, ``lmi_map``: sampled LMIs solved by a primal-dual
  interior-point method.
- ``lift``: Fejér bumps that raise λ_min F where it dips.
"""
