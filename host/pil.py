"""Processor in the loop: the firmware on a board (emulated or real) as a SampledController.

`PilController` has the constructor of `sim.kappa_controller.KappaController` (spec, tunables,
options, label) plus the board to use. Each `step` sends one PIL_STEP with the measurement and
the reference over the real protocol; the board runs the generated kappa_step in its firmware
and answers with the torque, u_unc, kappa, the ESO estimate and the cycles the step took. The
plant stays on the host (sim.simulate), so any scenario runs unchanged:

>>> with pil_session() as backend:                                  # doctest: +SKIP
...     result = run_scenario("fig12", kappa_backend=backend)

Before the first step the controller checks that the board runs firmware for this spec and
these options (refusing with the name of the spec the board runs), disarms it, turns telemetry
off and sets every tunable, checking that the board applied exactly the float32 value.
"""

from __future__ import annotations

import contextlib
from typing import Iterator

import numpy as np

from kappa.codegen import backends, manifest as manifest_module
from kappa.codegen.controller import ControllerOptions
from kappa.codegen.errors import KappaError
from kappa.codegen.spec import PlantSpec
from kappa.host.board import Board, BoardMismatch
from kappa.sim.interfaces import ControlOutput, Measurement, ReferenceSample, kappa_extras

__all__ = ["PilBackend", "PilController", "PilError", "pil_session", "spec_manifest"]


class PilError(KappaError):
    """The board cannot run this controller (other options, a parameter not applied)."""


def spec_manifest(spec: PlantSpec, options: ControllerOptions | None = None) -> dict:
    """The parts of a manifest a Board checks, computed from the spec itself."""
    options = (options or ControllerOptions()).validate()
    return {
        "spec": {"name": spec.name, "hash32": spec.hash32},
        "parameters": manifest_module.parameter_table(spec),
        "telemetry": manifest_module.telemetry_fields(spec),
        "options": options.to_json(),
        "generator": {"name": backends.GENERATOR_NAME, "version": backends.GENERATOR_VERSION},
    }


class PilController:
    """The kappa law running in the board's firmware, one PIL_STEP round trip per sample.

    Parameters
    ----------
    spec, tunables, options, label : as for KappaController. The board's firmware must have been
        generated for this spec and these options (HELLO reports both); else PilError.
    board : an open `host.board.Board` (may be shared between controllers; not closed here).
    numeric : the back end (codegen.backends): "float" (the float32 controller) or "fixed" (the
        fixed-point one); the board's firmware must run that one (HELLO numeric); else PilError.
    """

    def __init__(self, spec: PlantSpec, tunables: dict[str, float] | None = None,
                 options: ControllerOptions | None = None, label: str = "kappa-pil", *,
                 board: Board, numeric: str = "float") -> None:
        self.spec = spec
        self.options = (options or ControllerOptions()).validate()
        self.numeric = numeric = backends.get(numeric).numeric
        self.board = board
        self.label = label
        self.tunables = spec.tunable_values(tunables)
        self.sample_time = self.tunables["sample_time"]
        self.cycles: list[int] = []
        self._reset = True
        wanted = spec_manifest(spec, self.options)
        try:
            self.hello = board.check(wanted)
        except BoardMismatch as exc:
            raise PilError(f"{label}: {exc}") from None
        if self.hello.options != self.options:
            raise PilError(f"{label}: the run needs controller options {self.options.label}; the board's"
                           f" firmware was generated for {self.hello.options.label}: build firmware for them"
                           " or run the scenario in SIL")
        if self.hello.numeric != numeric:
            raise PilError(f"{label}: the run needs the {numeric} controller; the board's firmware runs the"
                           f" {self.hello.numeric} one: build it with kappa build --numeric {numeric}")
        if board.manifest is None or board.manifest.get("spec", {}).get("hash32") != spec.hash32:
            board.use_manifest(wanted)
        board.disarm()
        board.param_set("telemetry_decimation", 0)
        for name, value in self.tunables.items():
            applied = board.param_set(name, value)
            if applied != float(np.float32(value)):
                raise PilError(f"{label}: the board applied {name} = {applied!r}, not {value!r}")

    def reset(self, measurement: Measurement, reference: ReferenceSample) -> None:
        """The next step starts the ESO at that step's measurement (kappa_state_init)."""
        self._reset = True
        self.cycles = []

    def step(self, measurement: Measurement, reference: ReferenceSample) -> ControlOutput:
        gyro = measurement.gyro if measurement.gyro is not None else 0.0
        res = self.board.pil_step(measurement.position, gyro, reference.r, reference.rd, reference.rdd,
                                  reset=self._reset)
        self._reset = False
        self.cycles.append(res["cycles"])
        extras = kappa_extras(res["u_unc"], res["xh"], self.spec.b_nominal)
        extras.update(cycles=float(res["cycles"]), fault=float(bool(res["state"] & 0x02)))
        return ControlOutput(torque=res["u"], kappa=res["kappa"], extras=extras)


class PilBackend:
    """A kappa_backend for sim.scenarios.run_scenario that runs every kappa law on a board.

    With url "sim" each distinct option set gets its own emulated board running firmware
    generated and built for the spec, those options and the back end of `numeric`
    (host.firmware.build through codegen.backends: "float" or "fixed"); with a real port
    (or any other URL) all runs share that one board, which must hold firmware for the options
    the scenario asks for. Close it (or use it as a context manager) to stop the boards.
    """

    def __init__(self, url: str = "sim", *, spec_name: str | None = None, baud: int = 115200,
                 numeric: str = "float", spec: PlantSpec | None = None, **transport_kwargs) -> None:
        """spec_name: the spec file (name or path) the emulated board's firmware is generated from;
        spec: the spec object itself when it differs from that file's (an experiment's parameter
        file gives new nominal values): firmware is then generated for `spec`."""
        self.url = url
        self.spec_name = spec_name
        self.spec = spec
        self.baud = baud
        self.numeric = backends.get(numeric).numeric
        self.transport_kwargs = transport_kwargs
        self.boards: dict[str, Board] = {}
        self.controllers: list[PilController] = []

    def board_for(self, options: ControllerOptions) -> Board:
        key = options.label if self.url == "sim" else "*"
        if key not in self.boards:
            kwargs = dict(self.transport_kwargs)
            if self.url == "sim" and "elf" not in kwargs:
                kwargs["elf"] = self.firmware_for(options).elf
            self.boards[key] = Board.open(self.url, baudrate=self.baud, **kwargs)
        return self.boards[key]

    def firmware_for(self, options: ControllerOptions):
        """Firmware for the emulated board: the spec file's, or generated for `self.spec`."""
        from kappa.codegen.specs import DEFAULT_SPEC, load_spec
        from kappa.host import firmware

        if self.spec is None or self.spec.hash == load_spec(self.spec_name or DEFAULT_SPEC).hash:
            return firmware.build(spec=self.spec_name, options=options, baud=self.baud, numeric=self.numeric)
        build_dir = firmware.default_build_dir(self.spec_name, options, self.baud, self.numeric)
        build_dir = build_dir.with_name(f"{build_dir.name}-{self.spec.hash[:12]}")
        generated = _generate_for(self.spec, options, self.numeric, build_dir / "generated")
        return firmware.build(build_dir, generated=generated, baud=self.baud, numeric=self.numeric)

    def __call__(self, spec, tunables, options, label) -> PilController:
        options = (options or ControllerOptions()).validate()
        controller = PilController(spec, tunables, options, label, board=self.board_for(options),
                                   numeric=self.numeric)
        self.controllers.append(controller)
        return controller

    def close(self) -> None:
        for board in self.boards.values():
            board.close()
        self.boards.clear()

    def __enter__(self) -> "PilBackend":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _generate_for(spec: PlantSpec, options: ControllerOptions, numeric: str, out) -> object:
    """The generated C for a spec object (not a file), once per generator fingerprint
    (host.firmware.generate_into: the back end's firmware files)."""
    from kappa.host.firmware import generate_into

    return generate_into(spec, options, numeric, out)


@contextlib.contextmanager
def pil_session(url: str = "sim", **kwargs) -> Iterator[PilBackend]:
    """`with pil_session() as backend: run_scenario(name, kappa_backend=backend)`."""
    backend = PilBackend(url, **kwargs)
    try:
        yield backend
    finally:
        backend.close()
