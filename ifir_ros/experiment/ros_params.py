"""Bridge and controller parameters of one evaluation through the ROS graph.

The sections configure the nodes as `evaluation.evaluate` configures the objects they wrap (simulator,
payload, pose, noise seed, controller mode and rate), plus lockstep timing: the bridge advances
one controller period per command and the controller waits for this process's reference.
"""
from ifir_ros.runtime.clocks import SIM_DT

__all__ = ['graph_sections']


def graph_sections(setup, name, spec, controller_file):
    """Bridge and controller parameters of one evaluation, as `evaluation.evaluate` configures its objects.

    Parameters
    ----------
    setup : setup_config.Setup
    name : str
        Controller name (``pid``, ``ifir``, ``ifir_unconstrained``).
    spec : ControllerSpec
        The controller evaluated; its ``ts`` sets the lockstep period.
    controller_file : str
        Where `spec` was saved (the controller node loads it).

    Returns
    -------
    dict
        ``{'bridge': {...}, 'controller': {...}}`` of validated-type values.
    """
    period_ticks = int(round(spec.ts / SIM_DT))
    phase = setup.phase('eval')
    bridge = dict(setup.bridge)
    bridge.update(time_mode='lockstep', lockstep_period_ticks=period_ticks, payload=phase['payload'],
                  strip_length=float(phase['strip_length']), pose=phase['pose'],
                  seed=int(setup.exp['seed']), realtime_priority=0,
                  publish_twist=False)  # nobody reads it here; saves a Jacobian per tick
    controller = dict(setup.controller)
    controller.update(mode=spec.kind, rate_hz=1.0 / spec.ts, controller_file=str(controller_file),
                      pid_file='', allow_non_passive=(name == 'ifir_unconstrained'),
                      time_mode='lockstep', reference_lockstep=True, realtime_priority=0)
    return {'bridge': bridge, 'controller': controller}
