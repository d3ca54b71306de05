"""The true plant the controllers are simulated against.

Its physical parameters may differ from the spec's nominal ones (the controller's model), scaled
or set by name, which is how the paper's "20 % error in the arm lengths" (figs. 10-13) is
reproduced: the spec declares r1 and r2 uncertain by 20 % (`declared_error`). One control
period is integrated by fixed-step RK4 with the torque held (ZOH) and the disturbance evaluated
at the RK4 stage times, compiled once per (disturbance, sample time, substeps) into a CasADi
Function.

With a `motor` (sim.motor.DCMotor) the plant's input is the H-bridge duty instead of the torque:
the motor's torque G Kt (d Vs - Kt G x2) / R enters the right-hand side at every RK4 stage, so
the back-EMF follows the rate within the period. The motor's values are an input of the compiled
Function (`PlantStepper.set_motor`), so a motor whose parameters change (the emulated board's,
host.pins) needs no rebuild.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import casadi as ca
import numpy as np

from kappa.codegen.errors import SpecError
from kappa.codegen.spec import PlantSpec
from kappa.sim.disturbances import Disturbance, NoDisturbance
from kappa.sim.motor import DCMotor

#: Longest RK4 substep [s] used when `substeps` is not given.
MAX_SUBSTEP_S = 0.5e-3


def declared_error(spec: PlantSpec, direction: str = "upper") -> dict[str, float]:
    """Scale factors putting every parameter the spec declares uncertain at the edge of its band.

    direction "upper": 1 + uncertainty (the lever arm: r1 and r2 x1.2, the paper's 20 % arm-length
    error), "lower": 1 - uncertainty, "nominal": none. Parameters declared exact are not scaled.
    """
    if direction not in ("upper", "lower", "nominal"):
        raise ValueError(f"direction {direction!r}: choose upper, lower or nominal")
    if direction == "nominal":
        return {}
    sign = 1.0 if direction == "upper" else -1.0
    return {p.name: 1.0 + sign * p.uncertainty for p in spec.physical if p.uncertainty}


def arm_length_error(spec: PlantSpec, fraction: float) -> dict[str, float]:
    """Scale factors {"r1": 1 + fraction, "r2": 1 + fraction}: arm lengths off by `fraction`."""
    names = {p.name for p in spec.physical}
    missing = sorted({"r1", "r2"} - names)
    if missing:
        raise SpecError(
            f"spec {spec.name!r} has no arm-length parameters {missing} (it has {sorted(names)});"
            " use declared_error(spec) (the spec's declared uncertainties) for this plant"
        )
    return {"r1": 1.0 + fraction, "r2": 1.0 + fraction}


def default_substeps(sample_time: float) -> int:
    """Fewest RK4 substeps per sample with each substep <= MAX_SUBSTEP_S."""
    return max(1, math.ceil(sample_time / MAX_SUBSTEP_S - 1e-9))


def rk4_substeps(rhs, x, t0, dt, substeps: int):
    """`substeps` classical RK4 steps of dx/dt = rhs(x, t) from (x, t0), dt apart: the plant's
    period (PlantModel) and the tuner's batch (sim.tuning.batch) build the same expression
    from this one loop, so their results agree bit for bit."""
    for i in range(substeps):
        t = t0 + i * dt
        k1 = rhs(x, t)
        k2 = rhs(x + dt / 2 * k1, t + dt / 2)
        k3 = rhs(x + dt / 2 * k2, t + dt / 2)
        k4 = rhs(x + dt * k3, t + dt)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


class PlantStepper:
    """Fast scalar evaluation of a one-period Function through CasADi's buffer interface.

    A plain `Function.__call__` costs ~10 us per argument in conversions; the buffer call costs
    well under 1 us, which is what makes 10 000-step runs cheap.
    """

    def __init__(self, function: ca.Function, motor: DCMotor | None = None) -> None:
        self.function = function
        self._x = np.zeros(2)
        self._u = np.zeros(1)
        self._t0 = np.zeros(1)
        self._out = np.zeros(2)
        self._args = [self._x, self._u, self._t0]
        self.motor = motor
        if function.n_in() == 4:
            self._motor = np.zeros(MOTOR_VALUES)
            self._args.append(self._motor)
            self.set_motor(motor or DCMotor())
        try:
            self._buffer, self._trigger = function.buffer()
        except AttributeError:  # CasADi without Function.buffer: slow but correct
            self._buffer = None
            return
        for i, arr in enumerate(self._args):
            self._buffer.set_arg(i, memoryview(arr))
        self._buffer.set_res(0, memoryview(self._out))

    def set_motor(self, motor: DCMotor) -> None:
        """The motor's values from the next call on (a plant with a motor only)."""
        if len(self._args) < 4:
            raise ValueError("this plant has no motor: its input is the torque")
        self.motor = motor
        self._motor[:] = motor_vector(motor)

    def __call__(self, x1: float, x2: float, u: float, t0: float) -> list[float]:
        """[x1, x2] one sample after t0 [s], from (x1 [rad], x2 [rad/s]) with u held (the torque
        [N m], or with a motor the duty)."""
        if self._buffer is None:
            return np.asarray(self.function([x1, x2], u, t0, *self._args[3:])).ravel().tolist()
        self._x[0] = x1
        self._x[1] = x2
        self._u[0] = u
        self._t0[0] = t0
        self._trigger()
        return self._out.tolist()


#: motor values the period Function takes: Kt, R, Vs, G, duty limit
MOTOR_VALUES = 5


def motor_vector(motor: DCMotor) -> list[float]:
    return [motor.torque_constant, motor.resistance, motor.supply_voltage, motor.gear_ratio, motor.duty_limit]


class PlantModel:
    """The true plant x'' = f_true(x) + b_true u + d(t) of a spec.

    physical_scale : multipliers on the spec's nominal physical values, e.g. {"r1": 1.2, "r2": 1.2}
        (see `declared_error`); None or {} is the nominal plant.
    physical_set : values [the parameters' units] that replace nominal ones outright; a name may
        not be both scaled and set.
    motor : the DC motor and H-bridge in front of the plant (sim.motor.DCMotor); the input is
        then the duty in [-1, 1] (clipped to the motor's limit) and u in the equation above is the
        motor's torque. None: the torque is applied as commanded (an ideal actuator).
    """

    def __init__(self, spec: PlantSpec, physical_scale: dict[str, float] | None = None,
                 physical_set: dict[str, float] | None = None, motor: DCMotor | None = None) -> None:
        self.spec = spec
        self.motor = motor
        self.physical_scale = dict(physical_scale or {})
        self.physical_set = dict(physical_set or {})
        names = [p.name for p in spec.physical]
        for what, given in (("physical_scale", self.physical_scale), ("physical_set", self.physical_set)):
            unknown = sorted(set(given) - set(names))
            if unknown:
                raise SpecError(f"{what} names {unknown} are not parameters of spec {spec.name!r} ({names})")
        both = sorted(set(self.physical_scale) & set(self.physical_set))
        if both:
            raise SpecError(f"physical parameters {both} are both scaled and set: give one")
        self.physical_values = {
            p.name: float(self.physical_set[p.name]) if p.name in self.physical_set
            else p.value * float(self.physical_scale.get(p.name, 1.0))
            for p in spec.physical
        }
        self._p = ca.DM([self.physical_values[n] for n in names])
        self._rhs = spec.plant_function()
        x = ca.vertcat(spec.position, spec.velocity)
        drift = ca.densify(ca.substitute([spec.drift], [spec.physical_symbols], [self._p])[0])
        self._drift = ca.Function("f_true", [x], [drift], ["x"], ["f"])
        gain = ca.substitute([spec.input_gain], [spec.physical_symbols], [self._p])[0]
        self.b_true = float(ca.evalf(gain))
        self._periods: dict[tuple, ca.Function] = {}

    def describe(self) -> str:
        motor = f" with {self.motor.describe()}" if self.motor is not None else ""
        if not self.physical_scale and not self.physical_set:
            return f"{self.spec.name} (nominal){motor}"
        changes = [f"{k} x{v:g}" for k, v in sorted(self.physical_scale.items())]
        changes += [f"{k} = {v:g}" for k, v in sorted(self.physical_set.items())]
        return f"{self.spec.name} ({', '.join(changes)}){motor}"

    # ----------------------------------------------------------------- integration
    def one_period(
        self,
        disturbance: Disturbance | None = None,
        sample_time: float = 0.002,
        substeps: int | None = None,
    ) -> ca.Function:
        """(x[2], u, t0) -> x_next: RK4 over [t0, t0 + sample_time], u held, d(t) at stage times;
        with a motor (x[2], duty, t0, motor[MOTOR_VALUES]) -> x_next."""
        disturbance = disturbance or NoDisturbance()
        substeps = default_substeps(sample_time) if substeps is None else int(substeps)
        if substeps < 1 or not sample_time > 0.0:
            raise ValueError(f"need sample_time > 0 and substeps >= 1, got {sample_time}, {substeps}")
        key = (disturbance.key, float(sample_time), substeps, self.motor is not None)
        if key not in self._periods:
            self._periods[key] = self._build_period(disturbance, float(sample_time), substeps)
        return self._periods[key]

    def _build_period(self, disturbance: Disturbance, sample_time: float, substeps: int) -> ca.Function:
        sym = disturbance.symbol_type  # SX, or MX for a table look-up
        x0 = sym.sym("x", 2)
        u = sym.sym("u")
        t0 = sym.sym("t0")
        dt = sample_time / substeps
        m = sym.sym("motor", MOTOR_VALUES) if self.motor is not None else None

        def torque(x):
            if m is None:
                return u
            kt, res, vs, gear, limit = (m[i] for i in range(MOTOR_VALUES))
            duty = ca.fmin(ca.fmax(u, -limit), limit)
            return gear * kt / res * (duty * vs - kt * gear * x[1])   # sim.motor.DCMotor.torque

        def rhs(x: ca.SX, t: ca.SX) -> ca.SX:
            return self._rhs(x, torque(x), disturbance.expression(t), self._p)

        x = rk4_substeps(rhs, x0, t0, dt, substeps)
        if m is not None:
            return ca.Function(f"{self.spec.name}_motor_period", [x0, u, t0, m], [x],
                               ["x", "duty", "t0", "motor"], ["x_next"])
        return ca.Function(
            f"{self.spec.name}_period", [x0, u, t0], [x], ["x", "u", "t0"], ["x_next"]
        )

    def stepper(
        self, disturbance: Disturbance | None = None, sample_time: float = 0.002, substeps: int | None = None
    ) -> PlantStepper:
        """`one_period` wrapped for fast calls with plain floats (what `simulate` uses)."""
        return PlantStepper(self.one_period(disturbance, sample_time, substeps), self.motor)

    # ----------------------------------------------------------------- perturbation
    def f_true(self, x: Sequence) -> np.ndarray:
        """f_true(x1, x2) [rad/s^2], the true drift; x = (x1, x2) with scalars or equal-shape arrays."""
        x1, x2 = (np.asarray(v, dtype=float) for v in x)
        shape = np.broadcast(x1, x2).shape
        row = np.vstack([np.broadcast_to(x1, shape).ravel(), np.broadcast_to(x2, shape).ravel()])
        return np.asarray(self._drift.map(row.shape[1], "serial")(row)).reshape(shape)

    def eta_true(self, x: Sequence, t, disturbance: Disturbance | None = None) -> np.ndarray:
        """eta = f_true(x) + d(t) [rad/s^2]: the lumped perturbation the ESO's xh3 estimates."""
        f = self.f_true(x)
        if disturbance is None:
            return f
        return f + disturbance.evaluate(np.broadcast_to(np.asarray(t, dtype=float), f.shape))
