"""The plant spec: the single source of truth for controller, observer, C code and host tables.

A spec describes a plant of the paper's class (eq. 1-3)

    x1' = x2
    x2' = f(x1, x2) + b u + d,     b != 0 constant,   U_min <= u <= U_max

as CasADi SX expressions in named symbols, together with the physical parameters (nominal values
and units), the signal ranges every later stage needs (fixed-point formats, input checks), and the
tunable parameters with their bounds. `PlantSpec.validate` refuses anything not of that form with
a message that names the offending part. Builders live in `codegen/specs/*.py`; see
`codegen.specs.lever_arm` for the default.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import numbers
import re
from dataclasses import dataclass, field
from functools import cached_property

import casadi as ca

from kappa.codegen.errors import ParameterError, SpecError

#: Signal ranges every spec must declare (name -> what it bounds).
REQUIRED_RANGES: dict[str, str] = {
    "position": "measured and reference position x1, r",
    "velocity": "velocity x2, measured or estimated, and reference velocity r'",
    "acceleration": "reference acceleration r''",
    "eta": "lumped perturbation eta = f + d (the ESO's extended state)",
}

#: Tunable parameters every spec must declare (name -> what the controller uses it for).
REQUIRED_TUNABLES: dict[str, str] = {
    "prediction_time": "h of eq. 10-14",
    "observer_eps": "eps of eq. 41 (ESO poles at -1/eps)",
    "torque_limit": "symmetric bound on |u|, inside [U_min, U_max]",
    "control_weight": "w of eq. 10-11",
    "sample_time": "control period Ts",
}

#: a spec's name: it becomes part of C identifiers, file names and CasADi Function names (letters,
#: digits and single underscores inside), and HELLO carries it in 16 bytes
SPEC_NAME = re.compile(r"[A-Za-z][A-Za-z0-9]*(?:_[A-Za-z0-9]+)*")
SPEC_NAME_MAX = 16
#: symbols, physical parameters, tunables and range keys: C identifiers (tunables become macros)
IDENTIFIER = re.compile(r"[A-Za-z][A-Za-z0-9_]*")
IDENTIFIER_MAX = 32
#: the three signals a spec names: its symbol fields and the keys of PlantSpec.units
SIGNAL_ROLES = ("position", "velocity", "torque")


@dataclass(frozen=True)
class PhysicalParameter:
    """A named physical constant of the plant with its nominal value; `symbol` enters the ODE.

    `uncertainty` is how far the true value may be from `value`, as a fraction of it (0.2: within
    +-20 %), or None for a parameter known exactly (g). Experiments use it for the true plant of
    a test ("every uncertain parameter 20 % high"); it is not part of the controller, so it does
    not enter the spec's hash.
    """

    name: str
    value: float
    unit: str
    doc: str = ""
    uncertainty: float | None = None
    symbol: ca.SX = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "symbol", ca.SX.sym(self.name))
        u = self.uncertainty
        if u is not None and not (isinstance(u, (int, float)) and math.isfinite(u) and 0.0 <= u < 1.0):
            raise SpecError(f"physical parameter {self.name}: uncertainty {u!r} must be a fraction in [0, 1)"
                            " of the nominal value, or None")

    def with_value(self, value: float) -> "PhysicalParameter":
        """The same parameter (same symbol, so the ODE still refers to it) with another value."""
        new = PhysicalParameter(self.name, float(value), self.unit, self.doc, self.uncertainty)
        object.__setattr__(new, "symbol", self.symbol)
        return new


@dataclass(frozen=True)
class SignalRange:
    """Closed interval [min, max] a signal is declared to stay in, in `unit`."""

    name: str
    min: float
    max: float
    unit: str
    doc: str = ""

    def contains(self, value: float) -> bool:
        return self.min <= value <= self.max


#: When a tunable may change (Tunable.armed); the same names as codegen.protocol.ARMED.
ARMED_CLASSES = ("safe", "lower_only", "disarmed_only")


@dataclass(frozen=True)
class Tunable:
    """A parameter the user may change at run time (over serial), with bounds and a default.

    `kind` is "float" or "int"; an "int" tunable holds whole numbers only (a mode selector).
    `armed` says when the board takes a new value (ARMED_CLASSES): "safe" armed or not,
    "lower_only" armed only to a value no higher than the one in force (a limit), "disarmed_only"
    only while the motor is off. A tunable that does not say is "disarmed_only": a value nobody
    classed is not changed under a running motor.
    """

    name: str
    default: float
    min: float
    max: float
    unit: str
    doc: str = ""
    kind: str = "float"
    armed: str = "disarmed_only"

    def __post_init__(self) -> None:
        if self.armed not in ARMED_CLASSES:
            raise SpecError(f"tunable {self.name}: armed must be one of {', '.join(ARMED_CLASSES)},"
                            f" not {self.armed!r}")

    def check(self, value: float) -> float:
        """Return `value` as stored, or raise ParameterError saying why it is refused."""
        value = float(value)
        if not math.isfinite(value):
            raise ParameterError(f"{self.name}: {value} is not a finite number")
        if self.kind == "int" and value != round(value):
            raise ParameterError(f"{self.name}: {value} is not a whole number")
        if not self.min <= value <= self.max:
            raise ParameterError(
                f"{self.name}: {value:g} {self.unit} is outside [{self.min:g}, {self.max:g}]"
            )
        return value


@dataclass(frozen=True)
class PlantSpec:
    """A second-order plant x'' = f(x, x') + b u + d with everything the toolchain derives from it.

    Parameters
    ----------
    name, doc : identification; `name` becomes part of generated file names.
    position, velocity, torque : scalar SX symbols x1, x2 and u.
    ode : the pair (x1', x2') as SX expressions in the three symbols above and the
        physical parameters' symbols. x1' must be exactly `velocity`.
    physical : named constants with nominal values (the controller's model).
    input_bounds : (U_min, U_max) of eq. 3 in the torque unit; must contain 0.
    ranges : SignalRange for each name in REQUIRED_RANGES.
    tunables : Tunable for each name in REQUIRED_TUNABLES, plus any extras (reference settings).
    units : units of position, velocity and torque, for tables and plots.
    source : the file the spec was loaded from (codegen.specs.load_spec sets it), for messages;
        not part of the spec's identity.
    """

    name: str
    doc: str
    position: ca.SX
    velocity: ca.SX
    torque: ca.SX
    ode: tuple[ca.SX, ca.SX]
    physical: tuple[PhysicalParameter, ...]
    input_bounds: tuple[float, float]
    ranges: dict[str, SignalRange]
    tunables: tuple[Tunable, ...]
    units: dict[str, str] = field(
        default_factory=lambda: {"position": "rad", "velocity": "rad/s", "torque": "N m"}
    )
    source: str | None = field(default=None, compare=False, repr=False)

    @property
    def label(self) -> str:
        """How messages name the spec: spec 'name', and the file it came from if any."""
        return f"spec {self.name!r}" + (f" (file {self.source})" if self.source else "")

    # ----------------------------------------------------------------- validation
    def validate(self) -> "PlantSpec":
        """Check the spec is of the supported form; return it, or raise SpecError naming the part.

        A spec is untrusted input: names must match `SPEC_NAME` / `IDENTIFIER` (they are pasted
        into C, file names and CasADi); units and docs may hold any text (the generator escapes
        them where it pastes them) but must be strings; numbers must be real numbers.
        """
        self._validate_names_and_types()
        self._validate_symbols()
        self._validate_ode()
        self._validate_bounds_and_ranges()
        self._validate_tunables()
        return self

    def _validate_names_and_types(self) -> None:
        if not isinstance(self.name, str) or not SPEC_NAME.fullmatch(self.name) or len(self.name) > SPEC_NAME_MAX:
            raise SpecError(
                f"spec name {self.name!r} is not allowed: up to {SPEC_NAME_MAX} letters, digits and single"
                " underscores, starting with a letter (it becomes part of C names and file names)"
            )
        where = f"spec {self.name!r}"
        _check_text(self.doc, f"{where}: doc")
        for what, items, kind in (("physical", self.physical, PhysicalParameter),
                                  ("tunables", self.tunables, Tunable)):
            if not isinstance(items, (tuple, list)) or not all(isinstance(x, kind) for x in items):
                raise SpecError(f"{where}: {what} must be a tuple of {kind.__name__}")
        if not isinstance(self.ranges, dict) or not all(isinstance(r, SignalRange) for r in self.ranges.values()):
            raise SpecError(f"{where}: ranges must be a dict of name -> SignalRange")
        if not isinstance(self.units, dict) or sorted(self.units) != sorted(SIGNAL_ROLES):
            raise SpecError(f"{where}: units must be a dict with exactly the keys {', '.join(SIGNAL_ROLES)}")
        for role, unit in self.units.items():
            _check_text(unit, f"{where}: unit of {role}")
        if not (isinstance(self.input_bounds, (tuple, list)) and len(self.input_bounds) == 2
                and all(_is_real(v) for v in self.input_bounds)):
            raise SpecError(f"{where}: input_bounds must be two numbers (U_min, U_max)")
        symbols = [getattr(self, role).name() for role in SIGNAL_ROLES if isinstance(getattr(self, role), ca.SX)
                   and getattr(self, role).is_symbolic()]
        for kind, name in ([("symbol", n) for n in symbols] + [("physical parameter", p.name) for p in self.physical]
                           + [("tunable", t.name) for t in self.tunables]
                           + [("range", key) for key in self.ranges]):
            _check_identifier(name, f"{where}: {kind}")
        for p in self.physical:
            _check_numbers(f"{where}: physical parameter {p.name}", value=p.value)
            _check_text(p.unit, f"{where}: unit of physical parameter {p.name}")
            _check_text(p.doc, f"{where}: doc of physical parameter {p.name}")
        for key, r in self.ranges.items():
            _check_numbers(f"{where}: range {key!r}", min=r.min, max=r.max)
            _check_text(r.unit, f"{where}: unit of range {key!r}")
            _check_text(r.doc, f"{where}: doc of range {key!r}")
        for t in self.tunables:
            _check_numbers(f"{where}: tunable {t.name}", default=t.default, min=t.min, max=t.max)
            _check_text(t.unit, f"{where}: unit of tunable {t.name}")
            _check_text(t.doc, f"{where}: doc of tunable {t.name}")
        clash = sorted({n for n in symbols if symbols.count(n) > 1} | (set(symbols) & {p.name for p in self.physical}))
        if clash:
            raise SpecError(f"{where}: the names {clash} are used by more than one symbol or physical parameter")
        names = [t.name for t in self.tunables]
        if len({n.upper() for n in names}) != len(set(names)):
            raise SpecError(f"{where}: tunable names repeat when upper-cased (C macros): {names}")

    def _validate_symbols(self) -> None:
        for role in ("position", "velocity", "torque"):
            sym = getattr(self, role)
            if not isinstance(sym, ca.SX) or sym.numel() != 1 or not sym.is_symbolic():
                raise SpecError(f"spec {self.name!r}: {role} must be one scalar SX symbol")
        names = [p.name for p in self.physical]
        if len(set(names)) != len(names):
            raise SpecError(f"spec {self.name!r}: physical parameter names repeat: {names}")
        for p in self.physical:
            if not math.isfinite(p.value):
                raise SpecError(f"spec {self.name!r}: physical parameter {p.name} is not finite")

    def _validate_ode(self) -> None:
        if len(self.ode) != 2:
            raise SpecError(
                f"spec {self.name!r}: the ode must have two rows (x1', x2'), got {len(self.ode)}:"
                " only second-order plants x'' = f(x, x') + b u + d are supported"
            )
        first, accel = (ca.SX(e) for e in self.ode)
        if first.numel() != 1 or accel.numel() != 1:
            raise SpecError(f"spec {self.name!r}: each ode row must be a scalar expression")
        if not ca.is_equal(ca.simplify(first), self.velocity, 10):
            raise SpecError(
                f"spec {self.name!r}: ode[0] must be the velocity {self.velocity} (x1' = x2),"
                f" got {first}: the plant is not in second-order form"
            )
        allowed = {self.position.name(), self.velocity.name(), self.torque.name()}
        allowed |= {p.name for p in self.physical}
        unknown = sorted({s.name() for s in ca.symvar(accel)} - allowed)
        if unknown:
            raise SpecError(
                f"spec {self.name!r}: ode[1] uses undeclared symbols {unknown};"
                " declare them as physical parameters"
            )
        b = ca.jacobian(accel, self.torque)
        if ca.depends_on(b, self.torque):
            raise SpecError(
                f"spec {self.name!r}: b = d(x2')/du = {b} depends on the input u:"
                " the plant must be affine in u (eq. 1)"
            )
        if ca.depends_on(b, ca.vertcat(self.position, self.velocity)):
            raise SpecError(
                f"spec {self.name!r}: b = d(x2')/du = {b} depends on the state;"
                " eq. 1 needs a constant b"
            )
        if not math.isfinite(self.b_nominal) or self.b_nominal == 0.0:
            raise SpecError(f"spec {self.name!r}: b = {self.b_nominal} at nominal values; b != 0 needed")

    def _validate_bounds_and_ranges(self) -> None:
        lo, hi = self.input_bounds
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= 0.0 <= hi and lo < hi):
            raise SpecError(
                f"spec {self.name!r}: input_bounds {self.input_bounds} must be finite with"
                " U_min <= 0 <= U_max and U_min < U_max"
            )
        for name, what in REQUIRED_RANGES.items():
            rng = self.ranges.get(name)
            if rng is None:
                raise SpecError(f"spec {self.name!r}: missing signal range {name!r} ({what})")
            if not (math.isfinite(rng.min) and math.isfinite(rng.max) and rng.min < rng.max):
                raise SpecError(
                    f"spec {self.name!r}: range {name!r} = [{rng.min}, {rng.max}] must be finite"
                    " with min < max"
                )

    def _validate_tunables(self) -> None:
        names = [t.name for t in self.tunables]
        if len(set(names)) != len(names):
            raise SpecError(f"spec {self.name!r}: tunable names repeat: {names}")
        for name, what in REQUIRED_TUNABLES.items():
            if name not in names:
                raise SpecError(f"spec {self.name!r}: missing tunable {name!r} ({what})")
        for t in self.tunables:
            if t.kind not in ("float", "int"):
                raise SpecError(f"spec {self.name!r}: tunable {t.name} has kind {t.kind!r}")
            if not (math.isfinite(t.min) and math.isfinite(t.max) and t.min <= t.default <= t.max):
                raise SpecError(
                    f"spec {self.name!r}: tunable {t.name} needs finite min <= default <= max,"
                    f" got [{t.min}, {t.max}] with default {t.default}"
                )
        positive = ("prediction_time", "observer_eps", "sample_time")
        for name in positive:
            if self.tunable(name).min <= 0.0:
                raise SpecError(f"spec {self.name!r}: tunable {name} must have min > 0")
        limit = self.tunable("torque_limit")
        if limit.min < 0.0 or limit.max > max(-self.input_bounds[0], self.input_bounds[1]):
            raise SpecError(
                f"spec {self.name!r}: torque_limit range [{limit.min}, {limit.max}] must lie"
                f" in [0, max(|U_min|, U_max)] of input_bounds {self.input_bounds}"
            )
        if self.tunable("control_weight").min < 0.0:
            raise SpecError(f"spec {self.name!r}: control_weight must have min >= 0")

    # ----------------------------------------------------------------- derived model
    @cached_property
    def physical_symbols(self) -> ca.SX:
        return ca.vertcat(*[p.symbol for p in self.physical]) if self.physical else ca.SX(0, 1)

    @cached_property
    def physical_nominal(self) -> list[float]:
        return [p.value for p in self.physical]

    @cached_property
    def acceleration(self) -> ca.SX:
        return ca.SX(self.ode[1])

    @cached_property
    def drift(self) -> ca.SX:
        """f(x1, x2; p) of eq. 1: the acceleration with u = 0."""
        return ca.substitute(self.acceleration, self.torque, ca.SX(0))

    @cached_property
    def input_gain(self) -> ca.SX:
        """b(p) of eq. 1."""
        return ca.jacobian(self.acceleration, self.torque)

    @cached_property
    def b_nominal(self) -> float:
        fn = ca.Function("b", [self.physical_symbols], [self.input_gain])
        return float(fn(self.physical_nominal))

    def nominal_drift(self, position: ca.SX, velocity: ca.SX) -> ca.SX:
        """f_nom(x1, x2): the drift with nominal physical values, in new position/velocity."""
        expr = ca.substitute(
            [self.drift],
            [self.position, self.velocity, self.physical_symbols],
            [position, velocity, ca.DM(self.physical_nominal)],
        )[0]
        return expr

    def plant_function(self) -> ca.Function:
        """xdot = F(x[2], u, d, p): the true plant with disturbance d added to x2' (eq. 1)."""
        x = ca.vertcat(self.position, self.velocity)
        d = ca.SX.sym("d")
        rhs = ca.vertcat(self.velocity, self.acceleration + d)
        return ca.Function(
            f"{self.name}_plant",
            [x, self.torque, d, self.physical_symbols],
            [rhs],
            ["x", "u", "d", "p"],
            ["xdot"],
        )

    # ----------------------------------------------------------------- tunables
    def tunable(self, name: str) -> Tunable:
        for t in self.tunables:
            if t.name == name:
                return t
        known = ", ".join(t.name for t in self.tunables)
        raise ParameterError(f"unknown parameter {name!r}; known: {known}")

    def tunable_defaults(self) -> dict[str, float]:
        return {t.name: t.default for t in self.tunables}

    def tunable_values(self, overrides: dict[str, float] | None = None) -> dict[str, float]:
        """Defaults with `overrides` applied, each checked against its bounds."""
        values = self.tunable_defaults()
        for name, value in (overrides or {}).items():
            values[name] = self.tunable(name).check(value)
        return values

    def with_physical(self, values: dict[str, float]) -> "PlantSpec":
        """A new spec whose physical parameters named in `values` have those nominal values.

        What `kappa generate --params FILE` and an experiment's parameter file apply (identified
        values become the controller's model); the hash of the result reflects the values. A name
        the spec does not have, or a value that is not a finite number, is refused (SpecError).
        """
        known = [p.name for p in self.physical]
        unknown = sorted(set(values) - set(known))
        if unknown:
            raise SpecError(f"spec {self.name!r} has no physical parameter {', '.join(map(repr, unknown))};"
                            f" it has {', '.join(known)}")
        for name, value in values.items():
            number = isinstance(value, (int, float)) and not isinstance(value, bool)
            if not (number and math.isfinite(value)):
                raise SpecError(f"spec {self.name!r}: physical parameter {name} = {value!r} is not a finite number")
        physical = tuple(p.with_value(values[p.name]) if p.name in values else p for p in self.physical)
        return dataclasses.replace(self, physical=physical).validate()

    def physical_value(self, name: str) -> float:
        for p in self.physical:
            if p.name == name:
                return p.value
        raise SpecError(f"spec {self.name!r} has no physical parameter {name!r}")

    # ----------------------------------------------------------------- identity
    def canonical(self) -> dict:
        """Everything that defines the spec, as plain JSON-able data (the hash's input)."""
        return {
            "name": self.name,
            "symbols": [self.position.name(), self.velocity.name(), self.torque.name()],
            "ode": [str(ca.SX(e)) for e in self.ode],
            "physical": [[p.name, repr(float(p.value)), p.unit] for p in self.physical],
            "input_bounds": [repr(float(v)) for v in self.input_bounds],
            "ranges": {
                k: [repr(float(r.min)), repr(float(r.max)), r.unit] for k, r in sorted(self.ranges.items())
            },
            "tunables": [
                [t.name, t.kind, repr(float(t.default)), repr(float(t.min)), repr(float(t.max)), t.unit,
                 t.armed]
                for t in self.tunables
            ],
            "units": dict(sorted(self.units.items())),
        }

    @cached_property
    def hash(self) -> str:
        """SHA-256 of the canonical form, hex: the same on every run and machine."""
        blob = json.dumps(self.canonical(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(blob.encode()).hexdigest()

    @property
    def hash32(self) -> int:
        """First 32 bits of `hash`: what travels in the firmware's handshake."""
        return int(self.hash[:8], 16)


def _is_real(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _check_numbers(where: str, **values) -> None:
    for key, value in values.items():
        if not _is_real(value):
            raise SpecError(f"{where}: {key} must be a number, got {type(value).__name__} {value!r}")


def _check_identifier(name, where: str) -> None:
    if not isinstance(name, str) or not IDENTIFIER.fullmatch(name) or len(name) > IDENTIFIER_MAX:
        raise SpecError(
            f"{where} name {name!r} is not allowed: up to {IDENTIFIER_MAX} letters, digits and underscores,"
            " starting with a letter (it becomes part of C names)"
        )


def _check_text(text, where: str) -> None:
    """Units and docs: any characters (escaped where pasted), but a str that UTF-8 can encode."""
    if not isinstance(text, str):
        raise SpecError(f"{where} must be a string, got {type(text).__name__}")
    try:
        text.encode("utf-8")
    except UnicodeEncodeError as exc:
        raise SpecError(f"{where} {text!r} is not valid text: {exc.reason} at index {exc.start}") from None


def standard_tunables(
    torque_limit: float,
    prediction_time: float = 0.2,
    observer_eps: float = 0.02,
    sample_time: float = 0.002,
    reference_amplitude: float = 1.0,
    reference_frequency: float = 0.2,
) -> tuple[Tunable, ...]:
    """The tunables every spec needs, with the paper's lever-arm choices as defaults.

    Arm-time classes: the gains and the references may change armed within their ranges; the
    torque limit may be lowered armed, not raised; the sample time (the period and the ESO's
    discretisation) only disarmed."""
    return (
        Tunable("prediction_time", prediction_time, 0.02, 1.0, "s",
                "prediction time h of eq. 10: closed-loop poles at (-1 +- j)/h (eq. 14)", armed="safe"),
        Tunable("observer_eps", observer_eps, 0.005, 0.5, "s",
                "ESO time constant eps: observer poles at -1/eps (eq. 41-45)", armed="safe"),
        Tunable("torque_limit", torque_limit, 0.0, torque_limit, "N m",
                "symmetric torque limit; the clamp of eq. 21 uses [-limit, limit]", armed="lower_only"),
        Tunable("control_weight", 0.0, 0.0, 10.0, "rad^2/(N m)^2",
                "weight w on u^2 in J (eq. 10-11); 0 gives the constrained law of eq. 21", armed="safe"),
        Tunable("sample_time", sample_time, 0.001, 0.02, "s",
                "control period Ts; the ESO is discretised for it", armed="disarmed_only"),
        Tunable("reference_mode", 0, 0, 3, "",
                "on-board reference: 0 step, 1 harmonic, 2 periodic multi-sine, 3 streamed",
                kind="int", armed="safe"),
        Tunable("reference_amplitude", reference_amplitude, -3.0, 3.0, "rad",
                "step height or sine amplitude of the on-board reference", armed="safe"),
        Tunable("reference_frequency", reference_frequency, 0.0, 5.0, "Hz",
                "base frequency of the harmonic and periodic references", armed="safe"),
    )
