"""Virtual reference feedback tuning: from a record to the least-squares problem.

- ``reference_model``: ``ReferenceModel`` M_r (first and second order), ZOH discretisation, inverse.
- ``virtual_error``: resampling, the virtual error, prefilters, segments, instruments.
- ``gram``: the Gram matrix of the iFIR regressor by correlations.
- ``regularization``: TC / DC kernel priors on the taps.
- ``smoothness``: the price on the iFIR's gain above the loop's band (a quadratic in the taps).
"""
