"""What the probe record predicts of the evaluation: each controller's NRMSE per non-Bode profile.

The prediction runs before any closed-loop evaluation, on a model identified from the record alone.
"""
import numpy as np

from ifir_ros.core.errors import InputError
from ifir_ros.core.prediction import arm_model
from ifir_ros.core.prediction import channel as prediction
from ifir_ros.params.nodes import controller_config
from ifir_ros.experiment.evaluation import profile_tests

__all__ = ['predict', 'prediction_arm', 'ifir_predicted_to_lose']


def predict(setup, data, specs, plant=None, notes=None):
    """Predicted NRMSE per non-Bode profile and controller, from the probe data alone.

    A Cartesian record with its joint record is predicted on its arm model (``core/prediction/arm_model.py``),
    run from the evaluation's start pose with the controller's pose task; any other record, and one
    whose joint record cannot identify the arm, on the channel model (``plant``, or fitted here to
    ``data``: ``core/prediction/channel.py``). Both models are at the record's own period (1 kHz), so the
    references are the evaluation's own profiles sampled there, and each controller runs with the
    runtime's timing.

    Parameters
    ----------
    notes : dict, optional
        Gets ``prediction_fallback``, the arm model's refusal, when the channel model predicts a
        Cartesian record in its place, and ``predicted_torque``: per profile and controller the
        predicted command's ``torque_rms`` and ``torque_rate_rms`` (`metrics.torque_figures`; joint
        torque on the arm model, the channels' input, joint torque or Cartesian force, on the
        channel model), None where the loop diverges.

    Returns
    -------
    (dict profile -> {name: NRMSE or None}, model) : model is 'arm' or 'channels'.
    """
    arm, refusal = prediction_arm(setup, data)
    if notes is not None:
        notes.pop('prediction_fallback', None)      # a cached training's note is of its own run
        if refusal is not None:
            notes['prediction_fallback'] = refusal
    if arm is None and plant is None:
        plant = prediction.line_corrected_plant(data)
    ts = data.ts
    references = {}
    for profile, _, duration, reference in profile_tests(setup):
        if profile != 'bode':
            references[profile] = reference(np.arange(int(round(duration / ts)) + 1) * ts)
    if arm is None:
        loops, kind = prediction.predict_loops(plant, specs, references, setup.model), 'channels'
    else:
        model, q0, gains = arm
        loops, kind = prediction.loop_predictions(
            lambda spec, r, command: arm_model.simulate_cartesian_loop(model, spec, r, q0, gains,
                                                                       command=command),
            specs, references, setup.model, ts, 7), 'arm'
    if notes is not None:
        notes['predicted_torque'] = {
            profile: {name: None if v is None else {k: v[k] for k in ('torque_rms', 'torque_rate_rms')}
                      for name, v in values.items()} for profile, values in loops.items()}
    return prediction.nrmse_of(loops), kind


def prediction_arm(setup, data):
    """((ArmModel, evaluation start pose, the controller's pose-task gains), None), or None and why
    not: no reason when the experiment is not Cartesian or the record has no joint record,
    ``arm model refused: field: reason`` when the joint record cannot identify the arm."""
    if setup.exp['space'] != 'cartesian' or not data.has_joint_record:
        return None, None
    from sim_bridge.state import named_poses
    try:
        model = arm_model.identify_arm(data)
    except InputError as err:
        return None, f'arm model refused: {err}'
    q0 = named_poses()[setup.exp['eval.pose']]
    return (model, q0, controller_config(dict(setup.controller)).task_gains), None


def ifir_predicted_to_lose(values):
    """Whether the passive iFIR is predicted to track worse than the PID ({name: NRMSE or None})."""
    pid, ifir = values.get('pid'), values.get('ifir')
    if 'pid' not in values or 'ifir' not in values:
        return False
    return ifir is None or (pid is not None and ifir > pid)
