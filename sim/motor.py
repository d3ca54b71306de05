"""The DC motor and H-bridge: the one actuator model of simulation, SIL, PIL and the emulated board.

A static (inductance-free) brushed DC motor behind a PWM H-bridge, driving the arm through a gear
(pulleys and belt) of ratio G = arm torque / motor torque:

    V = d Vs,   i = (V - Kt G omega) / R,   tau = G Kt i          (plant side, `torque`)

with duty d in [-duty_limit, duty_limit], supply Vs [V], winding resistance R [ohm], torque
constant Kt [N m/A] (= back-EMF constant [V s/rad] in SI units) and arm rate omega [rad/s].
The board inverts it (firmware/src/motor.c, `duty_counts` here mirrors it bit for bit up to float32
rounding):

    d = (R tau / (G Kt) + [backemf] Kt G omega_hat) / Vs           (board side)

and, before the law runs, bounds the torque to what that inversion can reach at the estimated
rate omega_hat (`torque_range`): the time-varying bounds of eq. 21 (see `tightened_bounds`).

The values are the board's `motor_*` parameters (kappa.codegen.protocol.BOARD_PARAMS, their
defaults here); the duty limit is the H-bridge's PWM full scale, (HAL_PWM_PERIOD - 1) /
HAL_PWM_PERIOD on the UNO (firmware/src/hal_pwm.h), fixed by the hardware rather than a parameter.
Written by hand: a handful of lines that must match the firmware's arithmetic exactly.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import numpy as np

from kappa.codegen import protocol as proto

#: Timer1 counts per PWM period on the UNO (firmware/src/hal_pwm.h HAL_PWM_PERIOD)
PWM_PERIOD_COUNTS = 800
#: PWM counts for the largest duty (OCR1A = ICR1 = HAL_PWM_PERIOD - 1)
PWM_FULL_SCALE = PWM_PERIOD_COUNTS - 1
#: the H-bridge's largest duty on the UNO: OCR1A / (ICR1 + 1) at full scale
BOARD_DUTY_LIMIT = PWM_FULL_SCALE / PWM_PERIOD_COUNTS

#: DCMotor field <- board parameter name
BOARD_PARAM_NAMES = {
    "torque_constant": "motor_torque_constant",
    "resistance": "motor_resistance",
    "supply_voltage": "motor_supply_voltage",
    "gear_ratio": "motor_gear_ratio",
    "backemf": "motor_backemf",
}


def _board_default(name: str) -> float:
    return float(next(p.default for p in proto.BOARD_PARAMS if p.name == name))


@dataclass(frozen=True)
class DCMotor:
    """Motor + H-bridge values (SI units, see the module docstring); defaults are the board's."""

    torque_constant: float = _board_default("motor_torque_constant")   # Kt [N m/A]
    resistance: float = _board_default("motor_resistance")             # R [ohm]
    supply_voltage: float = _board_default("motor_supply_voltage")     # Vs [V]
    gear_ratio: float = _board_default("motor_gear_ratio")             # G
    backemf: bool = bool(_board_default("motor_backemf"))              # board compensates Kt G omega_hat
    duty_limit: float = BOARD_DUTY_LIMIT                               # largest |duty|

    def __post_init__(self) -> None:
        for name in ("torque_constant", "resistance", "supply_voltage", "gear_ratio"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"motor {name} must be a positive finite number, got {value!r}")
        if not 0.0 < self.duty_limit <= 1.0:
            raise ValueError(f"motor duty_limit must be in (0, 1], got {self.duty_limit!r}")

    # ------------------------------------------------------------------ board parameters
    @classmethod
    def from_board_params(cls, values: dict[str, float], duty_limit: float = BOARD_DUTY_LIMIT) -> "DCMotor":
        """The motor a board's `motor_*` parameters describe (missing names: the defaults)."""
        kwargs = {field: values[name] for field, name in BOARD_PARAM_NAMES.items() if name in values}
        if "backemf" in kwargs:
            kwargs["backemf"] = bool(kwargs["backemf"])
        return cls(duty_limit=duty_limit, **{k: float(v) if k != "backemf" else v for k, v in kwargs.items()})

    def board_params(self) -> dict[str, float]:
        """{motor_* name: value} as the board's parameter table holds them."""
        return {name: float(getattr(self, field)) for field, name in BOARD_PARAM_NAMES.items()}

    def with_values(self, **values) -> "DCMotor":
        return replace(self, **values)

    def describe(self) -> str:
        d = asdict(self)
        return ("DC motor Kt {torque_constant:g} N m/A, R {resistance:g} ohm, Vs {supply_voltage:g} V, "
                "gear {gear_ratio:g}, back-EMF compensation {be}, duty limit {duty_limit:.4g}").format(
                    be="on" if self.backemf else "off", **d)

    # ------------------------------------------------------------------ plant side
    @property
    def torque_per_volt(self) -> float:
        """G Kt / R [N m/V]: arm torque per volt across the winding."""
        return self.gear_ratio * self.torque_constant / self.resistance

    @property
    def stall_torque(self) -> float:
        """Arm torque [N m] at standstill and the largest duty: G Kt duty_limit Vs / R."""
        return self.torque_per_volt * self.duty_limit * self.supply_voltage

    def torque(self, duty, velocity):
        """Arm torque [N m] at signed mean duty `duty` (clipped to the limit) and arm rate [rad/s]."""
        d = np.clip(duty, -self.duty_limit, self.duty_limit)
        emf = self.torque_constant * self.gear_ratio * np.asarray(velocity, dtype=float)
        out = self.torque_per_volt * (d * self.supply_voltage - emf)
        return float(out) if np.ndim(out) == 0 else out

    def delivered(self, counts: int, velocity: float) -> float:
        """motor.c's motor_delivered: the torque [N m] at `counts` PWM counts and rate `velocity`."""
        return self.torque(counts / PWM_PERIOD_COUNTS, velocity)

    def torque_expression(self, duty, velocity):
        """`torque` for CasADi symbols (the duty already inside its limit)."""
        return self.torque_per_volt * (duty * self.supply_voltage - self.torque_constant * self.gear_ratio * velocity)

    # ------------------------------------------------------------------ board side
    def _compensation(self) -> float:
        return self.torque_constant * self.gear_ratio if self.backemf else 0.0

    def torque_range(self, velocity: float) -> tuple[float, float]:
        """(lowest, highest) arm torque [N m] the board's inversion reaches inside the duty limit
        at estimated rate `velocity` [rad/s]: what the motor can deliver there (with back-EMF
        compensation off the board does not model the back-EMF, so neither does its range)."""
        k = self.torque_per_volt
        v = self.duty_limit * self.supply_voltage
        emf = self._compensation() * velocity
        return k * (-v - emf), k * (v - emf)

    def duty(self, torque: float, velocity: float) -> float:
        """Signed duty the board puts on the H-bridge for `torque` at estimated rate `velocity`,
        rounded to whole PWM counts and clipped as firmware/src/motor.c does (0 if not finite)."""
        return duty_counts(self, torque, velocity) / PWM_PERIOD_COUNTS


def duty_counts(motor: DCMotor, torque: float, velocity: float) -> int:
    """PWM counts of motor.c's motor_duty: float32 products (HAL_PWM_PERIOD counts per duty 1),
    clipped to +-max_counts (the duty limit), rounded half away from zero (lroundf); 0 if not finite."""
    return duty_counts_clipped(motor, torque, velocity)[0]


def duty_counts_clipped(motor: DCMotor, torque: float, velocity: float) -> tuple[int, bool]:
    """(`duty_counts`, clipped): clipped when the request lay more than half a count beyond the
    duty limit (motor.c's *clipped)."""
    f32 = np.float32
    per_duty = f32(PWM_PERIOD_COUNTS)
    max_counts = f32(max_counts_of(motor))
    per_torque = f32(per_duty * f32(motor.resistance)) / f32(f32(f32(motor.gear_ratio) * f32(motor.torque_constant))
                                                              * f32(motor.supply_voltage))
    per_velocity = (f32(f32(per_duty * f32(motor.torque_constant)) * f32(motor.gear_ratio)) / f32(motor.supply_voltage)
                    if motor.backemf else f32(0.0))
    counts = f32(f32(per_torque * f32(torque)) + f32(per_velocity * f32(velocity)))
    if not math.isfinite(float(counts)):
        return 0, False
    clipped = abs(float(counts)) > float(max_counts) + 0.5
    counts = min(max(float(counts), -float(max_counts)), float(max_counts))
    return int(math.floor(abs(counts) + 0.5)) * (1 if counts >= 0 else -1), clipped


def max_counts_of(motor: DCMotor) -> int:
    """PWM counts at the duty limit (HAL_PWM_PERIOD - 1 on the board)."""
    return int(math.floor(motor.duty_limit * PWM_PERIOD_COUNTS + 1e-9))


def tightened_bounds(declared: tuple[float, float], achievable: tuple[float, float]) -> tuple[float, float]:
    """The bounds of eq. 21 for one period: the tighter of the declared [u_lo, u_hi] and the
    motor's achievable range, always inside the declared one. Where the two do not overlap (a
    motor driven fast against its torque) both bounds sit at the declared bound nearest the
    achievable range: the torque limit holds whatever the motor does."""
    lo_d, hi_d = declared
    lo_a, hi_a = achievable
    lo, hi = max(lo_d, lo_a), min(hi_d, hi_a)
    if lo > hi:
        edge = hi_d if lo_a > hi_d else lo_d
        return edge, edge
    return lo, hi


def limit_warning(torque_limit: float, motor: DCMotor, what: str = "torque_limit", unit: str = "N m") -> str | None:
    """The line to print when a declared torque bound exceeds what `motor` can produce (its stall
    torque, the most it gives at any rate); None when it does not. Above it the board clamps to
    the motor's torque and reports duty_saturated: the declared limit is then never reached."""
    stall = motor.stall_torque
    if not abs(torque_limit) > stall * (1.0 + 1e-6):
        return None
    return (f"{what} {abs(torque_limit):g} {unit} is above the {stall:.4g} {unit} the motor can produce"
            f" (gear {motor.gear_ratio:g} x Kt {motor.torque_constant:g} N m/A x supply {motor.supply_voltage:g} V"
            f" x duty limit {motor.duty_limit:.5g} / R {motor.resistance:g} ohm, at standstill, less at speed):"
            " the board clamps to what the motor delivers there and sets duty_saturated")
