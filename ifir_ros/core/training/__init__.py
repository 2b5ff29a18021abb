"""Training: probe records to certified controller specs.

- ``options``: ``TrainingOptions`` and its groups, what a run is asked to do (typed, with units).
- ``preparation``: a record to the fit's signals at one period (resample, virtual error, prefilter);
  the period IV Gram.
- ``records``: several records (payloads, poses) joined into one whose cost is the weighted sum of
  theirs.
- ``pipeline``: prepare -> Gram -> solve -> certify -> specs; Theorem 1's ε rules.
- ``limits``: what a run checks before it allocates (rates, segment lengths, Gram memory).
"""
