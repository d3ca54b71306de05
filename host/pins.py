"""Full-peripheral runs: the firmware on the emulated board drives the plant through its pins.

The simavr harness, started with `--plant-socket` (firmware/emulator/plant_link.c), stops the
AVR every `period_cycles` and reports the signed mean duty the firmware put on the H-bridge
pins (duty from OCR1A/ICR1 while OC1A is connected, direction from the PB0/PB2 pins) over that period; `PinPlant` (a thread here) turns
it into a torque with the DC-motor model (`sim.motor.DCMotor`, the one the simulations use,
with the board's motor parameters), integrates the plant (`sim.plant.PlantModel` with that motor,
the back-EMF inside the integration) over the period and answers with
the encoder count of the new angle, which the harness plays out as quadrature edges on
PD2/PD3, and the arm's rate, which the harness's MPU-6050 model (`gyro=True`,
firmware/emulator/mpu6050.h) serves on the TWI bus. Firmware and plant run in lockstep, so a run
is deterministic.

The harness also sends the firmware's board parameter table as it is in RAM at the end of every
plant period (`--plant-board-params`): the emulated motor takes the board's `motor_*` values
once two periods in a row show them (a float caught half-written is not taken; `param_log`
records when), so board and plant agree on the motor within two plant periods (1 ms at the
default 8000 cycles), inside a control period (2 ms by default).

The arm is held at rest until the firmware first drives the motor (it is armed), and the plant
time starts there, which is when the on-board reference starts too.

>>> plant = PinPlant(spec)                                                 # doctest: +SKIP
>>> with Board.open("sim", elf=elf, extra_args=plant.harness_args) as b:
...     plant.start(); b.arm(); plant.wait_until(10.0, keepalive=b); b.disarm()
>>> plant.trace()["x1"]
"""

from __future__ import annotations

import math
import socket
import struct
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from kappa.codegen import protocol as proto
from kappa.codegen.spec import PlantSpec
from kappa.host.emulator import F_CPU_HZ
from kappa.sim.disturbances import Disturbance, NoDisturbance
from kappa.sim.motor import BOARD_PARAM_NAMES, DCMotor
from kappa.sim.plant import PlantModel

__all__ = ["PinPlant", "motor_params"]

RECORD = struct.Struct("<QdIi")   # cycle, drive, period, count (plant_link.h)
BOARD_VALUES = struct.Struct(f"<{len(proto.BOARD_PARAMS)}f")   # then the board parameter table
BOARD_NAMES = [p.name for p in proto.BOARD_PARAMS]
MOTOR_NAMES = set(BOARD_PARAM_NAMES.values())
REPLY = struct.Struct("<id")     # target count, arm rate [rad/s]


def motor_params(**overrides: float) -> dict[str, float]:
    """The board's motor and encoder parameters (codegen.protocol defaults, then overrides)."""
    values = {p.name: float(p.default) for p in proto.BOARD_PARAMS}
    values.update(overrides)
    return values


class PinPlant:
    """The plant side of a full-peripheral run (see the module docstring).

    Parameters
    ----------
    spec : the plant spec; `plant` defaults to its nominal PlantModel.
    disturbance : d(t) added to the plant, t from the release.
    board_params : motor and encoder parameters as on the board (`motor_params()`).
    period_cycles : lockstep period (8000 cycles = 0.5 ms).
    gyro : put the MPU-6050 model on the board's TWI bus, reading the arm's rate (without it
        nothing answers at 0x68, as with an unplugged sensor).
    record : keep every period's row for `trace()` (2000 rows per second of board time; the
        CLI's `--plant`, which may run for hours, does not).
    follow_board : the motor takes the board's motor_* parameters as they change (see the module
        docstring); False keeps `board_params` whatever the board holds (a mismatched motor).
    """

    def __init__(self, spec: PlantSpec, plant: PlantModel | None = None,
                 disturbance: Disturbance | None = None, board_params: dict[str, float] | None = None,
                 period_cycles: int = 8000, gyro: bool = False, record: bool = True,
                 follow_board: bool = True) -> None:
        self.spec = spec
        self.gyro = gyro
        self.record = record
        self.follow_board = follow_board
        self.params = motor_params(**(board_params or {}))
        self.motor = DCMotor.from_board_params(self.params)
        self.period_cycles = int(period_cycles)
        self.dt = self.period_cycles / F_CPU_HZ
        base = plant or PlantModel(spec)
        self.plant = PlantModel(base.spec, base.physical_scale, base.physical_set, motor=self.motor)
        self.disturbance = disturbance or NoDisturbance()
        self.stepper = self.plant.stepper(self.disturbance, self.dt)
        #: (cycle, {motor_* name: value}) at each change the plant took from the board
        self.param_log: list[tuple[int, dict[str, float]]] = []
        self._pending: dict[str, float] | None = None
        self.rad_per_count = 2 * math.pi / (4 * self.params["encoder_ppr"])
        if self.params["encoder_invert"]:
            self.rad_per_count = -self.rad_per_count
        self._tmp = tempfile.TemporaryDirectory(prefix="kappa-plant-")
        self.path = str(Path(self._tmp.name) / "plant.sock")
        self._listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self._listener.bind(self.path)
        self._listener.listen(1)
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.error: BaseException | None = None
        self.t = 0.0                      # plant time since the release [s]
        self.released_at: int | None = None   # cycle
        self.rows: list[tuple[float, float, float, float, float, int, int]] = []
        self.duty_log: list[tuple[int, float]] = []   # (cycle at the period's end, mean duty), all periods
        self.x = [0.0, 0.0]

    @property
    def harness_args(self) -> tuple[str, ...]:
        """extra_args for host.emulator.EmulatedBoard / open_transport("sim", ...)."""
        return ("--plant-socket", self.path, "--plant-period", str(self.period_cycles),
                "--plant-board-params", str(len(BOARD_NAMES))) + (("--mpu6050",) if self.gyro else ())

    def torque(self, duty: float, velocity: float) -> float:
        """Arm torque [N m] of the DC motor (sim.motor, the board's motor_* values in `params`) at
        the mean signed duty the pins showed (not clipped again) and arm rate `velocity`."""
        return DCMotor.from_board_params(self.params, duty_limit=1.0).torque(duty, velocity)

    def _follow(self, cycle: int, raw: bytes) -> None:
        """Take the board's motor_* values if they changed (a table of zeros: symbol not found)."""
        values = dict(zip(BOARD_NAMES, BOARD_VALUES.unpack(raw)))
        board = {n: float(values[n]) for n in MOTOR_NAMES}
        if not any(board.values()) or all(board[n] == self.params[n] for n in MOTOR_NAMES):
            self._pending = None
            return
        # the AVR writes a float a byte at a time and the harness may stop it in between: take a
        # new table once two periods in a row show it
        if board != self._pending:
            self._pending = board
            return
        try:
            motor = DCMotor.from_board_params(board)
        except ValueError:
            return
        self.params.update(board)
        self.motor = motor
        self.stepper.set_motor(motor)
        self.param_log.append((cycle, board))

    def start(self) -> "PinPlant":
        self._thread = threading.Thread(target=self._serve, name="kappa-pin-plant", daemon=True)
        self._thread.start()
        return self

    def _serve(self) -> None:
        try:
            self._listener.settimeout(30.0)
            conn, _ = self._listener.accept()
            conn.settimeout(30.0)
            with conn:
                while not self._stop.is_set():
                    data = _recv_exactly(conn, RECORD.size + BOARD_VALUES.size)
                    if data is None:
                        return
                    cycle, drive, period, count = RECORD.unpack_from(data)
                    if self.follow_board:
                        self._follow(cycle, data[RECORD.size:])
                    duty = drive / period
                    if self.record:
                        self.duty_log.append((cycle, duty))
                    if self.released_at is None and duty != 0.0:
                        self.released_at = cycle - period
                    if self.released_at is not None:
                        x1, x2 = self.x
                        tau = self.torque(duty, x2)     # at the period's start, for the trace
                        self.x = self.stepper(x1, x2, duty, self.t)
                        self.t += period / F_CPU_HZ
                        if self.record:
                            self.rows.append((self.t, self.x[0], self.x[1], tau, duty, count, cycle))
                    conn.sendall(REPLY.pack(int(round(self.x[0] / self.rad_per_count)), float(self.x[1])))
        except BaseException as exc:  # reported by wait_until / trace
            self.error = exc

    def wait_until(self, t_end: float, keepalive=None, timeout_s: float = 120.0) -> None:
        """Block until the plant time reaches t_end [s]; keepalive: a Board to send heartbeats."""
        deadline = time.monotonic() + timeout_s
        while self.t < t_end:
            if self.error is not None:
                raise RuntimeError(f"pin plant failed: {self.error!r}") from self.error
            if self._thread is not None and not self._thread.is_alive():
                raise RuntimeError("the harness closed the plant link")
            if time.monotonic() > deadline:
                raise TimeoutError(f"plant time {self.t:.3f} s after {timeout_s:g} s; wanted {t_end:g} s")
            if keepalive is not None:
                keepalive.pump(0.02, keepalive=True)
            else:
                time.sleep(0.02)

    def trace(self) -> dict[str, np.ndarray]:
        """t [s] since the release, x1 [rad], x2 [rad/s], tau [N m], duty, encoder count, cycle."""
        a = np.array(self.rows, dtype=float).reshape(-1, 7)
        return {"t": a[:, 0], "x1": a[:, 1], "x2": a[:, 2], "tau": a[:, 3], "duty": a[:, 4], "count": a[:, 5],
                "cycle": a[:, 6]}

    def tracking_rms(self, reference, t_end: float) -> float:
        """RMS of x1 - r(t) [rad] over the trace up to t_end [s]; reference: a sim.references
        Reference (its time is the plant's, from the release)."""
        tr = self.trace()
        keep = tr["t"] <= t_end
        r, _, _ = reference.evaluate(tr["t"][keep])
        return float(np.sqrt(np.mean((tr["x1"][keep] - r) ** 2)))

    def close(self) -> None:
        self._stop.set()
        self._listener.close()
        self._tmp.cleanup()

    def __enter__(self) -> "PinPlant":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _recv_exactly(conn: socket.socket, n: int) -> bytes | None:
    buf = b""
    while len(buf) < n:
        chunk = conn.recv(n - len(buf))
        if not chunk:
            return None
        buf += chunk
    return buf
