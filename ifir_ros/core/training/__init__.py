"""Training: a probe record to certified controller specs.

- ``pipeline``: resample -> virtual error -> Gram -> solve -> certify -> specs; Theorem 1's ε rule.
- ``limits``: what a run checks before it allocates (rates, segment lengths, Gram memory).
"""
