"""Self-tuning pole-placement controller (STR-PP) of seed 000, pure core (no FMI).

Units follow the paper (models.md A.1): angles in **deg**, the ARX input is the valve
voltage **deviation** ``u = U_valve - voltage_centre`` [V]. Per sample (models.md A.7):

1. RLS update of the ARX estimate ``theta = [a1, a2, b1, b2]`` of
   ``A(z^-1) y = B(z^-1) u`` with ``A = 1 + a1 z^-1 + a2 z^-2``, ``B = b1 z^-1 + b2 z^-2``;
2. pole-placement design: solve ``A P + B (Q' + beta) = D`` (eq. 10) for
   ``q0', q2', beta, gamma`` from the 4x4 system of eq. (11) (with ``x3 = a2 - f``,
   models.md A.3), keeping the last good design if the system is ill-conditioned;
3. optional 2-DOF reference prefilter (models.md A.7/A.9);
4. control law eq. (8) with the applied (saturated) past inputs, then saturation to
   the valve voltage limits.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fmus.common.parameters import Parameter
from fmus.common.rls import RLS_FORMS, RecursiveLeastSquares

#: seed 000 Table 1: ARX estimates [a1, a2, b1, b2] of each link (deg per V deviation)
TABLE1_THETA = {
    "link1": (-1.9374, 0.9386, 1.5, -1.4873),
    "link2": (-1.9023, 0.90625, -0.97435, 1.0156),
}

_INF = math.inf
#: the controller's real parameters as the FMU declares them (its units; the ARX model is
#: in deg and V of deviation, seed 000), with their defaults and admissible ranges
PARAMETERS = (
    Parameter("sample_time", "s", "Controller sample time Ts", 0.01, 0.0, _INF, True),
    Parameter("forgetting_factor", "1", "RLS forgetting factor lambda in (0, 1]", 0.99, 0.0, 1.0, True),
    Parameter("alpha", "1", "Desired closed-loop poles: alpha (double) and alpha +- j omega (z-plane)", 0.5),
    Parameter("omega", "1", "Imaginary part of the desired complex pole pair (z-plane)", 0.1),
    Parameter("a1_initial", "1", "Initial ARX a1 (default seed 000 Table 1, link 1)", TABLE1_THETA["link1"][0]),
    Parameter("a2_initial", "1", "Initial ARX a2", TABLE1_THETA["link1"][1]),
    Parameter("b1_initial", "deg/V", "Initial ARX b1", TABLE1_THETA["link1"][2]),
    Parameter("b2_initial", "deg/V", "Initial ARX b2", TABLE1_THETA["link1"][3]),
    Parameter("initial_covariance", "1", "RLS start covariance P(0) = p0 I, p0 > 0", 1.0, 0.0, _INF, True),
    Parameter("trace_bound", "1", "RLS covariance trace bound (inf: none)", 1e3, 0.0, _INF, True),
    Parameter("voltage_centre", "V", "Valve voltage of zero deviation (closed centre)", 5.0, 0.0, 10.0),
    Parameter("voltage_min", "V", "Lowest valve voltage command (saturation)", 4.5, 0.0, 10.0),
    Parameter("voltage_max", "V", "Highest valve voltage command (saturation)", 5.5, 0.0, 10.0),
    Parameter("rls_dead_zone", "rad", "RLS dead zone: samples whose a-priori angle prediction error is within "
              "it do not update the estimate (about 2-3 times the sensor noise or quantisation; 0: update on "
              "every sample)", 0.0, 0.0),
)
#: the other settings: name -> (default, description)
SETTINGS = {
    "prefilter": (False, "2-DOF reference prefilter cancelling the zero of B (bypassed while that zero is "
                  "outside the unit circle)"),
    "rls_form": ("covariance", "RLS implementation: covariance or ud (Bierman)"),
}
DEFAULTS = {p.name: p.default for p in PARAMETERS}
#: names of the four ARX start values, in the order of `initial_theta`
THETA_PARAMETERS = ("a1_initial", "a2_initial", "b1_initial", "b2_initial")

# Design guards (models.md A.4). The system (11) is singular when B(1) = b1 + b2 = 0
# or when A and B share a root (resultant a1 b1 b2 - a2 b1^2 - b2^2 = 0); the
# condition number catches the combination of both being small.
B_SUM_RELATIVE_TOLERANCE = 1e-3  # |b1 + b2| < tol (|b1| + |b2|)
RESULTANT_RELATIVE_TOLERANCE = 1e-6  # |res| < tol (|a1 b1 b2| + |a2| b1^2 + b2^2)
MAX_CONDITION_NUMBER = 1e8  # cond(M) of eq. (11)

# layout of the controller's own part of the flat state (after the RLS state)
_STATE_FIELDS = (
    "y1", "y2", "u1", "u2", "filtered_reference1",
    "q0", "q2", "beta", "gamma", "design_b1", "design_b2",
    "valve_voltage", "prediction_error", "design_held", "prefilter_active",
)


@dataclass(frozen=True)
class ControllerPolynomials:
    """Parameters of ``P = (1 - z^-1)(1 + gamma z^-1)`` and ``Q' = (1 - z^-1)(q0 + q2 z^-1)``
    plus the reference gain beta (seed 000 eqs. 5-7); q0, q2, beta in V/deg, gamma [-]."""

    q0: float
    q2: float
    beta: float
    gamma: float

    def as_array(self) -> np.ndarray:
        return np.array([self.q0, self.q2, self.beta, self.gamma])


@dataclass(frozen=True)
class StrPpOutputs:
    """Outputs after the last `StrPpController.step` (units as in the module docstring)."""

    valve_voltage: float  # [V]
    a1: float
    a2: float
    b1: float  # [deg/V]
    b2: float  # [deg/V]
    q0: float  # [V/deg]
    q2: float  # [V/deg]
    beta: float  # [V/deg]
    gamma: float  # [-]
    prediction_error: float  # a-priori RLS error [deg]
    design_held: bool  # True: this sample's design was ill-conditioned, the last good one is used
    prefilter_active: bool  # True: the reference went through the 2-DOF prefilter


def desired_polynomial(alpha: float, omega: float) -> np.ndarray:
    """Coefficients ``[1, d1, d2, d3, d4]`` of ``D(z^-1) = (1 - alpha z^-1)^2 (1 - 2 alpha z^-1 + (alpha^2 + omega^2) z^-2)``.

    The closed-loop poles are alpha (double) and alpha +- j omega (seed 000 eqs. 12, 14).
    """
    return np.array([
        1.0,
        -4.0 * alpha,
        6.0 * alpha**2 + omega**2,
        -2.0 * alpha * (2.0 * alpha**2 + omega**2),
        alpha**2 * (alpha**2 + omega**2),
    ])


def pole_placement_matrix(theta) -> np.ndarray:
    """The matrix M of seed 000 eq. (11), unknowns ordered ``[q0', q2', beta, gamma]``."""
    a1, a2, b1, b2 = theta
    return np.array([
        [b1, 0.0, b1, 1.0],
        [b2 - b1, b1, b2, a1 - 1.0],
        [-b2, b2 - b1, 0.0, a2 - a1],
        [0.0, -b2, 0.0, -a2],
    ])


def pole_placement_rhs(theta, desired) -> np.ndarray:
    """Right-hand side x of eq. (11): coefficients of ``D - (1 - z^-1) A`` at z^-1..z^-4.

    models.md A.3: ``x3 = d3 + a2 = a2 - f``; the extracted text's "-f - a2" is wrong.
    """
    a1, a2, _, _ = theta
    _, d1, d2, d3, d4 = desired
    return np.array([d1 + 1.0 - a1, d2 + a1 - a2, d3 + a2, d4])


def design_problem(theta, matrix=None) -> str | None:
    """Why the pole-placement system for `theta` is ill-conditioned, or None if it is fine
    (`matrix`: its `pole_placement_matrix`, if already built)."""
    a1, a2, b1, b2 = (float(p) for p in theta)
    if abs(b1 + b2) < B_SUM_RELATIVE_TOLERANCE * (abs(b1) + abs(b2)):
        return f"static gain B(1) = b1 + b2 = {b1 + b2:.3g} is almost zero"
    products = (a1 * b1 * b2, a2 * b1 * b1, b2 * b2)  # Python floats: overflow gives inf, no warning
    if not all(map(math.isfinite, products)):
        return f"ARX estimate {[a1, a2, b1, b2]} is out of floating-point range"
    resultant = products[0] - products[1] - products[2]
    scale = sum(map(abs, products))
    if abs(resultant) < RESULTANT_RELATIVE_TOLERANCE * scale:
        return f"A and B almost share a root (resultant {resultant:.3g})"
    if matrix is None:
        matrix = pole_placement_matrix(theta)
    # cond(M) as numpy.linalg.cond computes it (largest over smallest singular value, inf when singular)
    singular_values = np.linalg.svd(matrix, compute_uv=False)
    largest, smallest = float(singular_values[0]), float(singular_values[-1])
    condition = largest / smallest if smallest > 0.0 else math.inf
    if not condition <= MAX_CONDITION_NUMBER:
        return f"cond(M) = {condition:.3g} exceeds {MAX_CONDITION_NUMBER:.0e}"
    return None


def solve_pole_placement(theta, desired, matrix=None) -> ControllerPolynomials:
    """Controller polynomials from the linear system (11), solved numerically (`matrix`: its
    `pole_placement_matrix`, if already built)."""
    if matrix is None:
        matrix = pole_placement_matrix(theta)
    q0, q2, beta, gamma = np.linalg.solve(matrix, pole_placement_rhs(theta, desired))
    return ControllerPolynomials(float(q0), float(q2), float(beta), float(gamma))


def closed_form_pole_placement(theta, desired) -> ControllerPolynomials:
    """Controller polynomials from the closed form of models.md A.4 (replaces seed 000 eqs. 15-16)."""
    a1, a2, b1, b2 = theta
    x1, x2, x3, x4 = pole_placement_rhs(theta, desired)
    det = (b1 + b2) * (a1 * b1 * b2 - a2 * b1**2 - b2**2)
    beta = (x1 + x2 + x3 + x4) / (b1 + b2)
    gamma = (b1**3 * x4 - b1**2 * b2 * x3 + b1 * b2**2 * x2 - b2**3 * x1) / det
    q2 = (
        x4 * (b1 * b2 + b2**2 - a1 * b1**2 - a1 * b1 * b2 + a2 * b1**2)
        + a2 * (b1**2 * x3 - b1 * b2 * x2 + b2**2 * x1)
    ) / det
    q0 = (
        (a2 * b1 - a1 * b2) * (b1 * (x2 + x3 + x4) - b2 * x1)
        + b2 * (b1 + b2) * x3
        + (b2**2 - b1**2) * x4
    ) / det
    return ControllerPolynomials(float(q0), float(q2), float(beta), float(gamma))


def closed_loop_polynomial(theta, design: ControllerPolynomials) -> np.ndarray:
    """Coefficients (in z^-1, 5 of them) of ``A P + B (Q' + beta)``, seed 000 eq. (10)."""
    a1, a2, b1, b2 = theta
    A = np.array([1.0, a1, a2])
    B = np.array([0.0, b1, b2])
    P = np.array([1.0, design.gamma - 1.0, -design.gamma])  # eq. (6)
    Q_plus_beta = np.array([design.q0 + design.beta, design.q2 - design.q0, -design.q2])  # eq. (7) + beta
    return np.convolve(A, P) + np.convolve(B, Q_plus_beta)


class StrPpController:
    """Self-tuning pole-placement controller of one link (seed 000), stepped once per sample.

    The defaults are those of `PARAMETERS` and `SETTINGS`.

    Parameters
    ----------
    sample_time : float
        Ts > 0 [s]; `step` must be called once every Ts.
    forgetting_factor : float
        RLS lambda in (0, 1] [-].
    alpha, omega : float
        Desired closed-loop poles alpha (double) and alpha +- j omega in the z-plane [-].
        Poles on or outside the unit circle are allowed (the paper's unstable case)
        but put a message in `pop_warnings`.
    initial_theta : sequence of 4 floats
        Start estimate [a1, a2, b1, b2] (a in [-], b in deg/V); default Table 1, link 1.
    initial_covariance : float
        RLS P(0) = p0 I, p0 > 0.
    trace_bound : float
        RLS covariance trace bound > 0 (``math.inf``: none).
    voltage_centre, voltage_min, voltage_max : float
        Valve voltage at zero deviation and its limits [V], ``min < centre < max``.
    prefilter : bool
        Use the 2-DOF reference prefilter ``(b1 + b2)/(b1 + b2 z^-1)``, which cancels
        the zero of B; it is bypassed while that zero is outside the unit circle
        (``|b2| >= |b1|``).
    rls_form : {"covariance", "ud"}
        RLS implementation (numerically equivalent).
    rls_dead_zone : float
        RLS dead zone e_dz >= 0 [deg]: samples whose a-priori prediction error is
        within it do not update the estimate (models.md A.6: about 2-3 times the
        sensor noise or quantisation). 0 (default): update on every sample.

    Raises
    ------
    ValueError
        Naming the offending parameter; also if `initial_theta` gives an
        ill-conditioned design (there is no good controller to fall back on).
    """

    def __init__(
        self,
        *,
        sample_time: float = DEFAULTS["sample_time"],
        forgetting_factor: float = DEFAULTS["forgetting_factor"],
        alpha: float = DEFAULTS["alpha"],
        omega: float = DEFAULTS["omega"],
        initial_theta=tuple(DEFAULTS[name] for name in THETA_PARAMETERS),
        initial_covariance: float = DEFAULTS["initial_covariance"],
        trace_bound: float = DEFAULTS["trace_bound"],
        voltage_centre: float = DEFAULTS["voltage_centre"],
        voltage_min: float = DEFAULTS["voltage_min"],
        voltage_max: float = DEFAULTS["voltage_max"],
        prefilter: bool = SETTINGS["prefilter"][0],
        rls_form: str = SETTINGS["rls_form"][0],
        rls_dead_zone: float = math.degrees(DEFAULTS["rls_dead_zone"]),
    ) -> None:
        if not (math.isfinite(sample_time) and sample_time > 0.0):
            raise ValueError(f"sample_time must be finite and > 0, got {sample_time!r}")
        for name, value in (("alpha", alpha), ("omega", omega)):
            if not math.isfinite(value):
                raise ValueError(f"{name} must be finite, got {value!r}")
        for name, value in (
            ("voltage_centre", voltage_centre), ("voltage_min", voltage_min), ("voltage_max", voltage_max),
        ):
            if not math.isfinite(value):
                raise ValueError(f"{name} must be finite, got {value!r}")
        if not voltage_min < voltage_centre:
            raise ValueError(f"voltage_min ({voltage_min!r}) must be below voltage_centre ({voltage_centre!r})")
        if not voltage_centre < voltage_max:
            raise ValueError(f"voltage_max ({voltage_max!r}) must be above voltage_centre ({voltage_centre!r})")
        theta0 = np.array(initial_theta, dtype=float)
        if theta0.shape != (4,) or not np.all(np.isfinite(theta0)):
            raise ValueError(f"initial_theta must be 4 finite floats [a1, a2, b1, b2], got {initial_theta!r}")
        problem = design_problem(theta0)
        if problem is not None:
            raise ValueError(f"initial_theta gives an ill-conditioned pole-placement design: {problem}")
        if rls_form not in RLS_FORMS:
            raise ValueError(f"rls_form must be one of {RLS_FORMS}, got {rls_form!r}")
        if not (math.isfinite(rls_dead_zone) and rls_dead_zone >= 0.0):
            raise ValueError(f"rls_dead_zone must be finite and >= 0, got {rls_dead_zone!r} deg")

        self.sample_time = float(sample_time)
        self.alpha = float(alpha)
        self.omega = float(omega)
        self.voltage_centre = float(voltage_centre)
        self.voltage_min = float(voltage_min)
        self.voltage_max = float(voltage_max)
        self.prefilter = bool(prefilter)
        self.desired = desired_polynomial(self.alpha, self.omega)
        self._estimator = RecursiveLeastSquares(
            theta0,
            forgetting_factor=forgetting_factor,
            initial_covariance=initial_covariance,
            trace_bound=trace_bound,
            form=rls_form,
            dead_zone=rls_dead_zone,
        )
        self._initial_design = solve_pole_placement(theta0, self.desired)
        self._warnings: list[str] = []
        largest_pole = math.hypot(self.alpha, self.omega)  # |alpha +- j omega| >= |alpha|
        if largest_pole >= 1.0:
            self._warnings.append(
                f"designed closed-loop poles alpha={self.alpha:g} (double), {self.alpha:g} +- j{abs(self.omega):g} "
                f"reach |z| = {largest_pole:.4g} >= 1: the closed loop is not asymptotically stable by design"
            )
        if self.prefilter and not abs(theta0[3]) < abs(theta0[2]):
            self._warnings.append(
                f"reference prefilter bypassed: B zero {-theta0[3] / theta0[2]:.4g} of initial_theta "
                "is outside the unit circle"
            )
        self.reset()

    @property
    def forgetting_factor(self) -> float:
        return self._estimator.forgetting_factor

    @property
    def rls_form(self) -> str:
        return self._estimator.form

    def reset(self) -> None:
        """Back to the start: initial estimate and covariance, zero delay lines, initial design."""
        self._estimator.reset()
        self._y1 = self._y2 = 0.0  # y(k-1), y(k-2) [deg]
        self._u1 = self._u2 = 0.0  # applied u(k-1), u(k-2) [V deviation]
        self._voltage = self.voltage_centre  # last applied valve voltage [V]
        self._filtered_reference1 = 0.0  # prefilter output w_f(k-1) [deg]
        self._design = self._initial_design
        theta0 = self._estimator.parameters
        self._design_b1, self._design_b2 = float(theta0[2]), float(theta0[3])  # B of the design in force
        self._prediction_error = 0.0
        self._design_held = False
        self._prefilter_active = self.prefilter and abs(self._design_b2) < abs(self._design_b1)

    def pop_warnings(self) -> list[str]:
        """Messages for the caller's log since the last call (designed poles outside the
        unit circle, design held / released, prefilter bypassed / restored)."""
        messages, self._warnings = self._warnings, []
        return messages

    def step(self, reference_deg: float, measured_deg: float) -> float:
        """Advance one sample: estimate, design, control.

        Parameters
        ----------
        reference_deg : float
            Reference angle w(k) [deg].
        measured_deg : float
            Measured angle y(k) [deg].

        Returns
        -------
        float
            Valve voltage U(k) to apply until the next sample [V], within the limits.

        Raises
        ------
        ValueError
            If an input is NaN/inf or the estimator overflows; the state is unchanged.
        """
        if not math.isfinite(reference_deg):
            raise ValueError(f"reference_deg must be finite, got {reference_deg!r}")
        if not math.isfinite(measured_deg):
            raise ValueError(f"measured_deg must be finite, got {measured_deg!r}")
        y = float(measured_deg)
        w = float(reference_deg)
        estimator_state = self._estimator.snapshot()
        regressor = np.array([-self._y1, -self._y2, self._u1, self._u2])  # models.md A.1
        prediction_error = self._estimator.update(regressor, y)  # raises with state unchanged
        theta = self._estimator.parameters

        design, design_b1, design_b2, problem = self._design_for(theta)
        design_held = problem is not None

        # models.md A.7: the prefilter cancels the zero -b2/b1 of B, only if it is stable
        prefilter_active = self.prefilter and abs(design_b2) < abs(design_b1)
        if prefilter_active:
            w = ((design_b1 + design_b2) * w - design_b2 * self._filtered_reference1) / design_b1

        q0, q2, beta, gamma = design.q0, design.q2, design.beta, design.gamma
        u_demand = (  # seed 000 eq. (8), models.md A.2
            beta * w
            - (q0 + beta) * y
            - (q2 - q0) * self._y1
            + q2 * self._y2
            + (1.0 - gamma) * self._u1
            + gamma * self._u2
        )
        if math.isnan(u_demand):
            self._estimator.restore_snapshot(estimator_state)
            raise ValueError(
                f"control law overflowed for reference_deg={reference_deg!r}, measured_deg={measured_deg!r}; "
                "state unchanged"
            )
        voltage = min(max(self.voltage_centre + u_demand, self.voltage_min), self.voltage_max)

        self._note_transitions(problem, prefilter_active, design_b1, design_b2)
        self._y2, self._y1 = self._y1, y
        self._u2, self._u1 = self._u1, voltage - self.voltage_centre  # the applied input, A.2
        self._voltage = voltage
        self._filtered_reference1 = w
        self._design = design
        self._design_b1, self._design_b2 = design_b1, design_b2
        self._prediction_error = prediction_error
        self._design_held = design_held
        self._prefilter_active = prefilter_active
        return voltage

    def _design_for(self, theta):
        """(design, b1, b2 it was made for, problem) for estimate `theta`: a new design, or the
        last good one held (problem: why) while `theta` makes an ill-conditioned one."""
        matrix = pole_placement_matrix(theta)
        problem = design_problem(theta, matrix)
        if problem is not None:
            return self._design, self._design_b1, self._design_b2, problem
        return solve_pole_placement(theta, self.desired, matrix), float(theta[2]), float(theta[3]), None

    def _note_transitions(self, problem, prefilter_active: bool, design_b1: float, design_b2: float) -> None:
        """Queue a warning when the design starts or stops being held, or the prefilter switches."""
        design_held = problem is not None
        if design_held and not self._design_held:
            self._warnings.append(f"pole-placement design held at the last good controller: {problem}")
        if self._design_held and not design_held:
            self._warnings.append("pole-placement design well-conditioned again")
        if self.prefilter and prefilter_active != self._prefilter_active:
            self._warnings.append(
                "reference prefilter active" if prefilter_active
                else f"reference prefilter bypassed: B zero {-design_b2 / design_b1:.4g} is outside the unit circle"
            )

    @property
    def outputs(self) -> StrPpOutputs:
        """Outputs after the last step (before the first step: centre voltage, initial design)."""
        a1, a2, b1, b2 = self._estimator.parameters
        d = self._design
        return StrPpOutputs(
            valve_voltage=self._voltage,
            a1=float(a1), a2=float(a2), b1=float(b1), b2=float(b2),
            q0=d.q0, q2=d.q2, beta=d.beta, gamma=d.gamma,
            prediction_error=self._prediction_error,
            design_held=self._design_held,
            prefilter_active=self._prefilter_active,
        )

    _STEPPED = ("_y1", "_y2", "_u1", "_u2", "_voltage", "_filtered_reference1", "_design", "_design_b1",
                "_design_b2", "_prediction_error", "_design_held", "_prefilter_active")

    def snapshot(self) -> tuple:
        """The state `step` changes, cheaply copied (for going back after a refused step;
        `get_state` is the complete, serialisable form)."""
        return self._estimator.snapshot(), tuple(getattr(self, name) for name in self._STEPPED)

    def restore_snapshot(self, snapshot: tuple) -> None:
        """Go back to a `snapshot`."""
        estimator, values = snapshot
        self._estimator.restore_snapshot(estimator)
        for name, value in zip(self._STEPPED, values):
            setattr(self, name, value)

    @property
    def state_size(self) -> int:
        """Length of the flat state vector of `get_state`."""
        return self._estimator.state_size + len(_STATE_FIELDS)

    def get_state(self) -> np.ndarray:
        """Complete state as a flat float array: the RLS state (theta, P or U/d), then
        y(k-1), y(k-2), u(k-1), u(k-2), w_f(k-1), the design in force (q0, q2, beta,
        gamma and its b1, b2), valve voltage, prediction error and the two flags (0/1)."""
        own = np.array([
            self._y1, self._y2, self._u1, self._u2, self._filtered_reference1,
            self._design.q0, self._design.q2, self._design.beta, self._design.gamma,
            self._design_b1, self._design_b2,
            self._voltage, self._prediction_error, float(self._design_held), float(self._prefilter_active),
        ])
        return np.concatenate([self._estimator.get_state(), own])

    def set_state(self, state) -> None:
        """Restore a state produced by `get_state` of a controller with the same rls_form."""
        x = np.array(state, dtype=float)
        if x.shape != (self.state_size,):
            raise ValueError(f"controller state must have shape ({self.state_size},), got {x.shape}")
        if not np.all(np.isfinite(x)):
            raise ValueError("controller state contains non-finite values")
        n_rls = self._estimator.state_size
        own = dict(zip(_STATE_FIELDS, x[n_rls:].tolist()))
        if not self.voltage_min <= own["valve_voltage"] <= self.voltage_max:
            raise ValueError(f"controller state: valve voltage {own['valve_voltage']!r} V is outside the voltage limits")
        self._estimator.set_state(x[:n_rls])
        self._y1, self._y2 = own["y1"], own["y2"]
        self._u1, self._u2 = own["u1"], own["u2"]
        self._voltage = own["valve_voltage"]
        self._filtered_reference1 = own["filtered_reference1"]
        self._design = ControllerPolynomials(own["q0"], own["q2"], own["beta"], own["gamma"])
        self._design_b1, self._design_b2 = own["design_b1"], own["design_b2"]
        self._prediction_error = own["prediction_error"]
        self._design_held = own["design_held"] != 0.0
        self._prefilter_active = own["prefilter_active"] != 0.0
