"""Controllers and the law that runs them.

- ``ifir``: ``IFIRController`` (step, reset, state, bumpless swap), ``ifir_filter`` in batch.
- ``pid``: ``PIDController`` with the same methods, ``pid_filter`` in batch.
- ``spec``: ``ControllerSpec`` (what a controller file describes), ``make_controller``, and its
  ``frequency_response`` and ``band_gains`` in closed form.
- ``law``: ``VelocityLaw``, the tick law the runtime and the prediction run (the mean of the states
  since the last tick, e = r - y, the controller's step), and its ``JointOutput`` / ``CartesianOutput``.
"""
