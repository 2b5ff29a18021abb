"""What a training run is asked to do: the trainer's options, typed and grouped as its parameters are.

`TrainingOptions` holds the top-level choices (controller period, order, QP backend, baselines) and
one group per section of the trainer's parameters: `ReferenceModelOptions` (``reference_model.*``),
`PassivityOptions` (``passivity.*``), `VrftOptions` (``vrft.*``) and `PidOptions` (``pid.*``). A
group's field is named as its parameter after the section's dot, and its default is the
parameter's: the trainer's schema (``ifir_ros.params.nodes``) declares each parameter from the field,
and ``training_options`` there turns a validated trainer section into these objects. The values
are checked there, against the schema's ranges; the core reads them as given.

A field that a parameter may leave unset (its ROS value 0) is None here.
"""
from dataclasses import dataclass, field

from ifir_ros.core.errors import InputError
from ifir_ros.core.synthesis.types import SynthesisOptions
from ifir_ros.core.vrft.reference_model import ReferenceModel

__all__ = ['MIN_EPS_CANDIDATES', 'MAX_EPS_CANDIDATES', 'EPS_SELECTION_PROFILES', 'HF_RULE_WEIGHTS',
           'HF_RULE_TRACKING_COST',
           'ReferenceModelOptions',
           'PassivityOptions', 'VrftOptions', 'PidOptions', 'TrainingOptions']

# The predicted eps rule tries this many fractions of the PID margin at least and at most: each
# candidate costs one synthesis and one predicted run of the selection profile.
MIN_EPS_CANDIDATES = 1
MAX_EPS_CANDIDATES = 16


# The references the predicted eps rule may predict on (`prediction.channel.selection_reference`).
EPS_SELECTION_PROFILES = ('random_steps', 'step')

# The weights the pid rule of ``vrft.hf_gain_rule`` tries, in this order, until the iFIR's gain
# above the loop's band is at most the PID's (a decade apart: the band gain falls with the weight).
HF_RULE_WEIGHTS = (0.0, 1e-3, 1e-2, 1e-1, 1.0, 10.0)
# ... as long as the records predict the priced iFIR tracks the selection profile within this
# fraction of the unpriced one's NRMSE: smoothing is bought with at most 10 % of the tracking.
HF_RULE_TRACKING_COST = 0.1


@dataclass(frozen=True)
class ReferenceModelOptions:
    """The reference model M_r the closed loop is fitted to (``reference_model.*``).

    Attributes
    ----------
    kind : {'first_order', 'second_order', 'tf'}
        Which of the fields below define M_r.
    tau : float
        first_order: M_r = 1 / (tau s + 1) [s].
    wn : float
        second_order: natural frequency [rad/s].
    zeta : float
        second_order: damping ratio.
    num, den : tuple of float
        tf: numerator and denominator of M_r(s), highest power first.
    """

    kind: str = 'first_order'
    tau: float = 0.05
    wn: float = 10.0
    zeta: float = 0.7
    num: tuple = (1.0,)
    den: tuple = (0.05, 1.0)

    def as_params(self):
        """The ``reference_model`` block of a controller file: ``kind`` and the fields of that kind.

        Returns
        -------
        dict
            E.g. ``{'kind': 'first_order', 'tau': 0.05}``; ``num`` and ``den`` as lists.
        """
        own = {'first_order': ('tau',), 'second_order': ('wn', 'zeta'), 'tf': ('num', 'den')}[self.kind]
        params = {'kind': self.kind}
        for name in own:
            value = getattr(self, name)
            params[name] = list(value) if isinstance(value, tuple) else value
        return params

    def model(self, nc=1):
        """The `ReferenceModel` on ``nc`` channels (InputError naming ``reference_model.<field>``)."""
        return ReferenceModel.from_params(self.as_params(), nc=nc)


@dataclass(frozen=True)
class PassivityOptions:
    """Theorem 1's constraints on the iFIR and the margin eps they hold (``passivity.*``).

    Attributes
    ----------
    enforce : bool
        Apply the constraints (False: the passive iFIR is fitted unconstrained).
    eps : float
        The margin on the sampled F, in the plant's units [Nm s/rad or N s/m]; the floor of the
        pid and predicted rules.
    eps_rule : {'fixed', 'pid', 'predicted'}
        fixed: ``eps``; pid: max(eps, eps_fraction x the VRFT PID's certified min eig F);
        predicted: of the ``eps_fractions`` of that PID margin, the one whose passive iFIR the
        probe data predict to track a step best.
    eps_fraction : float
        The pid rule's fraction of the PID margin (the predicted rule's fallback).
    eps_shape : {'isotropic', 'pid'}
        MIMO margin of the pid and predicted rules: isotropic, F >= eps I; pid, F >= fraction
        (Kp + Kp') of the VRFT PID.
    eps_fractions : tuple of float
        The predicted rule's candidates, `MIN_EPS_CANDIDATES` to `MAX_EPS_CANDIDATES` of them
        (`candidate_fractions`).
    eps_selection_profile : {'random_steps', 'step'}
        The reference the predicted rule predicts each candidate on
        (`prediction.channel.selection_reference`): random steps in M_r's band, or the joint
        experiments' step.
    grid_M : int
        Theorem 1's M: the sampled grid q pi / M, q = 0..M.
    rho0 : float
        Theorem 1's rho0: ||H_0||_2 <= rho0.
    rho : float
        Theorem 1's rho: ||H_k||_2 <= rho0 rho^k, in (0, 1).
    certificate_grid : int
        Intervals of the dense grid on [0, pi] the certificate checks.
    max_rounds : int
        Exchange or cutting-plane rounds before the synthesis gives up.
    method : {'auto', 'dual', 'primal', 'ipm'}
        The synthesis method (`SynthesisOptions.method`).
    lift_gap : float
        Interior-point method: keep a Fejer-lifted controller whose cost is within this fraction
        of the lower bound (0: never lift; `SynthesisOptions.lift_gap`).
    """

    enforce: bool = True
    eps: float = 1e-4
    eps_rule: str = 'predicted'
    eps_fraction: float = 0.5
    eps_shape: str = 'pid'
    eps_fractions: tuple = (0.5, 1.0, 2.0, 4.0)
    eps_selection_profile: str = 'random_steps'
    grid_M: int = 1000
    rho0: float = 1e3
    rho: float = 0.995
    certificate_grid: int = 65536
    max_rounds: int = 40
    method: str = 'auto'
    lift_gap: float = 0.01

    def candidate_fractions(self):
        """The predicted rule's fractions as a list, refusing too few or too many.

        Raises
        ------
        InputError
            ``passivity.eps_fractions`` when it holds fewer than `MIN_EPS_CANDIDATES` or more than
            `MAX_EPS_CANDIDATES` fractions.
        """
        fractions = list(self.eps_fractions)
        if not MIN_EPS_CANDIDATES <= len(fractions) <= MAX_EPS_CANDIDATES:
            raise InputError('passivity.eps_fractions', f'needs {MIN_EPS_CANDIDATES} to {MAX_EPS_CANDIDATES} '
                                                        f'fractions, got {len(fractions)}')
        return fractions


@dataclass(frozen=True)
class VrftOptions:
    """From the record to the least-squares problem (``vrft.*``).

    Attributes
    ----------
    inverse : {'exact', 'fast_poles'}
        M_r^-1: exact and non-causal, or approximated with fast poles.
    fast_pole_tau : float or None
        The fast poles' time constant [s]; None: the controller period.
    prefilter : {'none', 'campi'}
        The prefilter L on u and e; campi: L = M_r (1 - M_r).
    iv : {'none', 'period'}
        Instrumental variables against the noise bias; period: the record one excitation period
        later.
    resample : {'mean', 'fir'}
        How the record is decimated to a controller period (``vrft.virtual_error.resample``).
    regularization : {'none', 'tc', 'dc'}
        Kernel prior on the FIR taps, its hyperparameters by marginal likelihood.
    max_condition : float
        Data whose Gram condition number exceeds this are refused as non-exciting, unless a ridge
        or a prior regularises the fit.
    hf_gain_rule : {'pid', 'fixed'}
        The price of the passive iFIR's gain above the loop's band, relative to the fit
        (``vrft.smoothness``: weight w adds w e_pow mean |C|_F^2 over the band to the cost). pid:
        the weights of `HF_RULE_WEIGHTS` in turn until the iFIR's RMS gain there is at most the
        VRFT PID's (fitted on the same data), as long as the records predict it tracks within
        `HF_RULE_TRACKING_COST` of the unpriced iFIR; fixed: ``hf_gain_weight``.
    hf_gain_weight : float
        The fixed rule's weight (the default, 0: no price).
    hf_band_start : float
        That band's lower edge, as a multiple of M_r's fastest pole; it ends at pi / ts. Every
        controller's gain there is reported (``band_gain``), penalised or not.
    """

    inverse: str = 'exact'
    fast_pole_tau: float = None
    prefilter: str = 'none'
    iv: str = 'none'
    resample: str = 'mean'
    regularization: str = 'none'
    max_condition: float = 1e13
    hf_gain_rule: str = 'fixed'
    hf_gain_weight: float = 0.0
    hf_band_start: float = 5.0


@dataclass(frozen=True)
class PidOptions:
    """The VRFT PID baseline, whose margin the pid and predicted eps rules also read (``pid.*``).

    Attributes
    ----------
    ts : float or None
        The period the PID runs at [s]; None: the iFIR's (`TrainingOptions.pid_ts`).
    fit_ts : float or None
        The period of the data its gains are fitted on [s]; None: ``ts``
        (`TrainingOptions.pid_fit_ts`). Kp, Ki, Kd keep their continuous-time meaning at any rate.
    derivative_filter_tau : float
        The derivative's filter time constant [s].
    passive : bool
        Constrain the gains to be passive (>= 0, or PSD).
    """

    ts: float = None
    fit_ts: float = None
    derivative_filter_tau: float = 0.0
    passive: bool = True


@dataclass(frozen=True)
class TrainingOptions:
    """Everything ``pipeline.train`` needs besides the record.

    Attributes
    ----------
    ts : float
        The iFIR's sample period [s]; a record at another rate is resampled to it.
    order : int
        m, the FIR length of the iFIR.
    ridge : float
        Ridge added to the Gram matrix, relative to its trace / p.
    solver : {'daqp', 'osqp', 'piqp', 'clarabel'}
        QP backend of the exchange method.
    baselines : tuple of str
        Controllers trained beside the passive iFIR: 'pid', 'ifir_unconstrained'.
    reference_model : ReferenceModelOptions
    passivity : PassivityOptions
    vrft : VrftOptions
    pid : PidOptions
    """

    ts: float = 0.005
    order: int = 500
    ridge: float = 0.0
    solver: str = 'daqp'
    baselines: tuple = ('pid',)
    reference_model: ReferenceModelOptions = field(default_factory=ReferenceModelOptions)
    passivity: PassivityOptions = field(default_factory=PassivityOptions)
    vrft: VrftOptions = field(default_factory=VrftOptions)
    pid: PidOptions = field(default_factory=PidOptions)

    @property
    def pid_ts(self):
        """The period the PID runs at (its controller file's ts) [s]."""
        return self.pid.ts or self.ts

    @property
    def pid_fit_ts(self):
        """The period of the data the PID gains are fitted on [s]."""
        return self.pid.fit_ts or self.pid_ts

    def synthesis_options(self, enforce_passivity, eps, ridge):
        """The iFIR synthesis's options: these choices at margin ``eps`` and relative ``ridge``.

        Parameters
        ----------
        enforce_passivity : bool
            False for the unconstrained baseline.
        eps : float
            Theorem 1's margin of this synthesis (a rule may pick it).
        ridge : float
            The ridge of this fit (the instrumental-variable Gram raises ``self.ridge`` to a floor).

        Returns
        -------
        SynthesisOptions
        """
        p = self.passivity
        return SynthesisOptions(
            enforce_passivity=enforce_passivity, eps=eps, grid_M=p.grid_M, rho0=p.rho0, rho=p.rho,
            ridge=ridge, solver=self.solver, method=p.method, max_rounds=p.max_rounds,
            certificate_grid=p.certificate_grid, lift_gap=p.lift_gap)
