"""The ``trainer:`` parameter block (CONTRACTS.md) shared by ``ifir_train`` and the trainer node."""
from dataclasses import dataclass

from .errors import InputError
from .params import Param, Schema, ROS_BUILTIN, load_parameter_file, node_section

TRAINER_SCHEMA = Schema('trainer', (
    Param('ts', 'double', 0.005, 'controller sample period [s]; data at another rate is resampled',
          min=0.0, min_exclusive=True, max=1.0),
    Param('order', 'int', 500, 'm, FIR length of the iFIR controller', min=1, max=20000),
    Param('reference_model.kind', 'string', 'first_order', 'reference model M_r',
          choices=('first_order', 'second_order', 'tf')),
    Param('reference_model.tau', 'double', 0.05, 'first order: 1/(tau s + 1) [s]',
          min=0.0, min_exclusive=True),
    Param('reference_model.wn', 'double', 10.0, 'second order natural frequency [rad/s]',
          min=0.0, min_exclusive=True),
    Param('reference_model.zeta', 'double', 0.7, 'second order damping ratio', min=0.0,
          min_exclusive=True),
    Param('reference_model.num', 'double[]', [1.0], 'tf numerator, highest power first'),
    Param('reference_model.den', 'double[]', [0.05, 1.0], 'tf denominator, highest power first'),
    Param('passivity.enforce', 'bool', True, "apply Theorem 1's constraints"),
    Param('passivity.eps', 'double', 1e-4, "Theorem 1's epsilon (margin on the sampled F)", min=0.0),
    Param('passivity.grid_M', 'int', 1000, "Theorem 1's M: initial sampled grid on [0, pi]", min=2),
    Param('passivity.rho0', 'double', 1e3, "Theorem 1's rho0: bound on ||H_0||", min=1.0),
    Param('passivity.rho', 'double', 0.995, "Theorem 1's rho: decay of the bounds ||H_k|| <= rho0 rho^k",
          min=0.0, max=1.0, min_exclusive=True, max_exclusive=True),
    Param('passivity.certificate_grid', 'int', 65536, 'dense grid of the passivity certificate', min=1024),
    Param('passivity.max_rounds', 'int', 40, 'exchange / cutting-plane rounds before giving up', min=1),
    Param('passivity.method', 'string', 'auto', 'auto: exchange method, handed to the interior-point '
          'method when many constraints bind (MIMO); dual / primal: exchange method only; ipm: '
          'interior-point method on the sampled LMIs', choices=('auto', 'dual', 'primal', 'ipm')),
    Param('passivity.lift_gap', 'double', 0.01, 'interior-point method: keep a Fejer-lifted controller '
          'whose cost is within this fraction of the lower bound instead of solving again (0: never lift)',
          min=0.0),
    Param('baselines', 'string[]', ['pid'], 'also train any of: pid, ifir_unconstrained'),
    Param('solver', 'string', 'daqp', 'QP backend', choices=('daqp', 'osqp', 'piqp', 'clarabel')),
    Param('ridge', 'double', 0.0, 'ridge regularisation added to the Gram matrix (relative to its trace/p)',
          min=0.0),
    Param('vrft.inverse', 'string', 'exact', 'M_r^-1: exact non-causal or fast_poles approximation',
          choices=('exact', 'fast_poles')),
    Param('vrft.fast_pole_tau', 'double', 0.0, 'fast pole time constant [s] (0: ts)', min=0.0),
    Param('vrft.prefilter', 'string', 'none', 'VRFT prefilter L applied to u and e',
          choices=('none', 'campi')),
    Param('vrft.iv', 'string', 'none', 'instrumental variables for the iFIR fit against noise bias: '
          'period = the record shifted by one period of the (periodic) probe excitation',
          choices=('none', 'period')),
    Param('vrft.resample', 'string', 'mean', 'anti-alias method when decimating data to ts',
          choices=('mean', 'fir')),
    Param('vrft.max_condition', 'double', 1e13, 'refuse data whose Gram condition number exceeds this '
          '(non-exciting input) unless ridge > 0', min=1.0),
    Param('pid.ts', 'double', 0.0, 'PID sample period [s] (0: same as ts)', min=0.0),
    Param('pid.fit_ts', 'double', 0.0, 'period of the data the PID gains are fitted on [s] (0: pid.ts). '
          'Kp, Ki, Kd keep their continuous-time meaning at any rate, so gains fitted at 200 Hz run '
          'at pid.ts; fitting at 1 kHz differentiates noise five times finer', min=0.0),
    Param('pid.derivative_filter_tau', 'double', 0.0, 'PID derivative filter time constant [s]', min=0.0),
    Param('pid.passive', 'bool', True, 'constrain PID gains to be passive (>= 0 / PSD)'),
    Param('data', 'string', '', 'probe data (.npz or rosbag2 dir) the trainer node trains on'),
    Param('out_dir', 'string', 'controllers', 'where the trainer node writes controller files'),
    Param('train_on_probe_done', 'bool', True, "train when the probe announces completion"),
))

BASELINES = ('pid', 'ifir_unconstrained')


@dataclass(frozen=True)
class TrainerConfig:
    """Validated trainer parameters, flat dotted names as in the YAML."""

    values: dict

    def __getitem__(self, name):
        return self.values[name]

    @property
    def reference_model(self):
        """The reference-model parameters as a dict (``kind`` plus its own fields)."""
        kind = self.values['reference_model.kind']
        fields = {'first_order': ('tau',), 'second_order': ('wn', 'zeta'), 'tf': ('num', 'den')}[kind]
        out = {'kind': kind}
        out.update({f: self.values[f'reference_model.{f}'] for f in fields})
        return out

    @property
    def pid_ts(self):
        """Period the PID runs at (its controller file's ts)."""
        return self.values['pid.ts'] or self.values['ts']

    @property
    def pid_fit_ts(self):
        """Period of the data the PID gains are fitted on."""
        return self.values['pid.fit_ts'] or self.pid_ts


def trainer_config(values):
    """Validate a flat or nested trainer parameter dict -> TrainerConfig."""
    checked = TRAINER_SCHEMA.validate(values, allow_unknown=ROS_BUILTIN)
    for name in checked['baselines']:
        if name not in BASELINES:
            raise InputError('baselines', f'{name!r} is not one of {", ".join(BASELINES)}')
    return TrainerConfig(checked)


def load_trainer_config(path):
    """Read the ``trainer`` section (or ``/**``) of a ROS 2 parameter YAML."""
    return trainer_config(node_section(load_parameter_file(path), 'trainer'))
