"""Pure numerical core: no rclpy, no mujoco, no parameter files.

Foundation modules, used by every room below:

- ``errors``: the exception tree (``IfirError``, ``InputError(field, msg)``, ``SynthesisError``, ...).
- ``validation``: input checks that raise one ``InputError`` naming the field.
- ``probe_data``: ``ProbeData``, the validated probe record every stage consumes.

Rooms, one per concept:

- ``controllers``: the iFIR and PID controllers, ``ControllerSpec``, and the tick law the runtime,
  the prediction and the arm model share.
- ``robot``: FR3 kinematics and limits, the passive pose task.
- ``signals``: reference profiles, the probe's excitation design, the excited band, metrics.
- ``vrft``: reference models, resampling and the virtual error, the Gram matrix, kernel priors.
- ``passivity``: F(θ) on grids, the certificate over all of [0, π], a controller file's check.
- ``synthesis``: Theorem 1's constrained fit (QP backends, exchange and interior-point methods,
  the margin, the lift) for the iFIR, and the passive VRFT PID.
- ``prediction``: closed-loop error predicted from the probe record alone (channel and arm models).
- ``training``: the whole run from a record to certified controller specs, with its limits and
  typed options.
"""
