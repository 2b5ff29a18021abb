"""File formats: what the package reads and writes, below the runtime.

- ``probe_file``: the probe ``.npz``; ``controller_file``: the controller ``.yaml``;
  ``plant_file``: the calibrated plant; ``output_set``: a training run's outputs, replaced as one.
- ``regular_file``: reading a file a user names without blocking; ``atomic``: atomic replacement.
- ``share``: where the shipped configuration files are.
"""
