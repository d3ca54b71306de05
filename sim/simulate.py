"""The closed-loop runner every scenario uses: sampled controller + true plant + sensors.

At each sample instant t_k = k Ts (Ts = controller.sample_time) the sensors read the true state,
the controller returns a torque, and the plant integrates one period with that torque held
(ZOH), applied as is: bounds are the controller's job, so unconstrained runs show the torques
the law asks for. With a motor in the plant (PlantModel(motor=...)) the controller must be
wrapped in sim.motor_drive.MotorDrive, the board's motor stage: the plant then gets its duty, and
u_applied is the motor's torque at that duty and the true rate at t_k. Delays are whole samples. Reference and disturbance are evaluated for the
whole grid up front, and the plant step goes through CasADi's buffer interface, so the loop's
cost is dominated by the controller itself.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from kappa.sim.disturbances import Disturbance, NoDisturbance
from kappa.sim.interfaces import ReferenceSample, SampledController
from kappa.sim.plant import PlantModel
from kappa.sim.references import Reference
from kappa.sim.sensors import SensorSuite, whole_samples

#: Show a progress bar (when asked) only for runs projected to take longer than this [s].
PROGRESS_MIN_S = 1.0
_PROBE_STEPS = (20, 200)  # steps after which the projected run time is checked


@dataclass
class Trace:
    """One closed-loop run, sampled at the control instants t_k (all arrays have len(t)).

    x1 [rad], x2 [rad/s] true state at t_k; y [rad] and gyro [rad/s] (nan without a gyro) what the
    controller received; r, rd, rdd the reference; u [N m] the commanded torque, u_applied the one
    the plant got over [t_k, t_k + Ts) (differs only with actuation delay); kappa of eq. 22;
    d [rad/s^2] the disturbance and eta = f_true(x) + d the true lumped perturbation at t_k;
    eta_effective = eta + b_true u_applied - b_nom u is what an ESO built on the nominal b
    actually converges to (it also absorbs input-gain error and actuation delay);
    extras the controller's ControlOutput.extras (nan where a key was missing).
    wall_time_s is the time spent in controller.step only (the paper's "simulation time"
    compares controller cost); total_wall_time_s is the whole run.
    """

    label: str
    sample_time: float
    t: np.ndarray
    x1: np.ndarray
    x2: np.ndarray
    y: np.ndarray
    gyro: np.ndarray
    r: np.ndarray
    rd: np.ndarray
    rdd: np.ndarray
    u: np.ndarray
    u_applied: np.ndarray
    kappa: np.ndarray
    d: np.ndarray
    eta: np.ndarray
    eta_effective: np.ndarray
    extras: dict[str, np.ndarray] = field(default_factory=dict)
    wall_time_s: float = 0.0
    total_wall_time_s: float = 0.0
    reports_kappa: bool = False
    diverged_at_s: float | None = None  # first t_k whose plant state was not finite
    meta: dict[str, str] = field(default_factory=dict)

    @property
    def error(self) -> np.ndarray:
        """Tracking error e = x1 - r [rad]."""
        return self.x1 - self.r

    @property
    def duration_s(self) -> float:
        return float(self.t[-1] - self.t[0]) if len(self.t) else 0.0


def simulate(
    controller: SampledController,
    plant: PlantModel,
    reference: Reference,
    duration_s: float,
    sensors: SensorSuite,
    disturbance: Disturbance | None = None,
    x0: tuple[float, float] = (0.0, 0.0),
    actuation_delay_s: float = 0.0,
    progress: bool = False,
    label: str | None = None,
    substeps: int | None = None,
) -> Trace:
    """Run `controller` against `plant` for duration_s [s]; samples at k Ts for k = 0..round(T/Ts).

    actuation_delay_s is rounded to whole samples; until the first command arrives the plant gets
    0 N m. `reports_kappa` on the trace comes from the controller attribute of that name if it has
    one, else from whether it reports "u_unc" in its extras (only kappa-type laws do).
    """
    total_start = time.perf_counter()
    disturbance = disturbance or NoDisturbance()
    ts = float(controller.sample_time)
    n = int(round(duration_s / ts)) + 1
    t = np.arange(n) * ts
    r, rd, rdd = reference.evaluate(t)
    r_list, rd_list, rdd_list, t_list = r.tolist(), rd.tolist(), rdd.tolist(), t.tolist()
    step_plant = plant.stepper(disturbance, ts, substeps)
    sensors.reset(ts)
    delay = whole_samples(actuation_delay_s, ts)
    queue: deque[float] = deque([0.0] * delay)
    motor = plant.motor
    if motor is not None and not hasattr(controller, "motor"):
        raise ValueError(f"plant {plant.describe()} takes a duty: wrap {controller.label!r} in"
                         " sim.motor_drive.MotorDrive (the board's motor stage)")

    x1s, x2s, ys, gyros = (np.full(n, np.nan) for _ in range(4))
    us, applied, kappas = (np.full(n, np.nan) for _ in range(3))
    extras: dict[str, np.ndarray] = {}
    x1, x2 = float(x0[0]), float(x0[1])
    clock = time.perf_counter
    controller_time = 0.0
    diverged_at = None
    bar = None

    measurement = sensors.read(0.0, x1, x2)
    controller.reset(measurement, ReferenceSample(r_list[0], rd_list[0], rdd_list[0]))
    loop_start = clock()
    try:
        for k in range(n):
            tk = t_list[k]
            if k:
                measurement = sensors.read(tk, x1, x2)
            reference_k = ReferenceSample(r_list[k], rd_list[k], rdd_list[k])
            c0 = clock()
            out = controller.step(measurement, reference_k)
            controller_time += clock() - c0
            u = out.torque
            x1s[k], x2s[k], ys[k], us[k], kappas[k] = x1, x2, measurement.position, u, out.kappa
            if measurement.gyro is not None:
                gyros[k] = measurement.gyro
            for key, value in out.extras.items():
                column = extras.get(key)
                if column is None:
                    column = extras[key] = np.full(n, np.nan)
                column[k] = value
            if motor is not None:
                u = out.extras["duty"]
            if delay:
                queue.append(u)
                u = queue.popleft()
            applied[k] = u if motor is None else motor.torque(u, x2)
            if k + 1 < n:
                x1, x2 = step_plant(x1, x2, u, tk)
                if not (math.isfinite(x1) and math.isfinite(x2)):
                    diverged_at = t_list[k + 1]
                    break
            if progress and bar is None and k in _PROBE_STEPS:
                bar = _maybe_progress_bar(n, k, clock() - loop_start, label or controller.label)
            if bar is not None and k % bar[2] == 0:
                bar[0].update(bar[1], completed=k)
    finally:
        if bar is not None:
            bar[0].stop()

    d = disturbance.evaluate(t)
    eta = plant.eta_true((x1s, x2s), t, disturbance)
    eta_effective = eta + plant.b_true * applied - plant.spec.b_nominal * us
    reports_kappa = getattr(controller, "reports_kappa", None)
    if reports_kappa is None:
        reports_kappa = "u_unc" in extras
    return Trace(
        label=label or controller.label,
        sample_time=ts,
        t=t, x1=x1s, x2=x2s, y=ys, gyro=gyros, r=r, rd=rd, rdd=rdd,
        u=us, u_applied=applied, kappa=kappas, d=d, eta=eta,
        eta_effective=eta_effective, extras=extras,
        wall_time_s=controller_time,
        total_wall_time_s=time.perf_counter() - total_start,
        reports_kappa=bool(reports_kappa),
        diverged_at_s=diverged_at,
        meta={
            "plant": plant.describe(),
            "reference": reference.describe(),
            "disturbance": disturbance.describe(),
            "sensors": sensors.describe(),
            "actuation_delay_samples": str(delay),
        },
    )


def _maybe_progress_bar(n: int, done: int, elapsed_s: float, label: str):
    """A transient rich bar on stderr if the projected run time exceeds PROGRESS_MIN_S."""
    if elapsed_s / max(done, 1) * n < PROGRESS_MIN_S:
        return None
    from rich.console import Console
    from rich.progress import Progress

    bar = Progress(console=Console(stderr=True), transient=True)
    task = bar.add_task(f"simulating {label}", total=n)
    bar.start()
    return bar, task, max(1, n // 200)
