"""Controllers and the law that runs them.

- ``ifir``: ``IFIRController`` (step, reset, state, bumpless swap), ``ifir_filter`` in batch.
- ``pid``: ``PIDController`` with the same methods, ``pid_filter`` in batch.
- ``spec``: ``ControllerSpec`` (what a controller file describes) and ``make_controller``.
"""
