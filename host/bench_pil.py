"""How fast PIL runs against SIL: `pil.realtime_factor` and `sil.realtime_factor` of `kappa bench`.

Both run the kappa-law runs of an experiment (fig12: "with ESO", 20 s, 10001 steps at Ts 2 ms)
one after the other in this process, with the same plant, sensors and reference: SIL with the
generated C built for the host (host.sil), PIL with that C in the firmware on the emulated board
(host.pil: the in-process simavr core, PIL_STEP over its 2 Mbaud UART, every step computed by the
firmware). The baselines of the experiment (no kappa law: the same code either way) are left out.
A realtime factor is the run's emulated plant time over the wall time from the controller's reset
to its last step, plant and sensors included (`realtime_factor`); `realtime_factor_cpu` is the
same over this thread's CPU time, which a machine shared with other work disturbs less. The board
answers through the real protocol: `bit_exact_with_sil` compares every torque and estimate.

`before` is the PIL the pty harness gives (host.emulator.EmulatedBoard, a second process, the
firmware at 115200 baud), over a shorter window of the same experiment, measured in the same run;
per step, the host's CPU time and the harness process's (`harness_cpu_us`: free-running, it keeps
emulating the sleeping chip's timer ticks between round trips, a core's worth of work nobody
waits for, on a machine where the host needs that core).

`per_step` is what one PIL_STEP round trip costs the emulated chip, exactly (cycles, instructions
executed, cycles asleep: simavr's counters, not timings), and what it costs this machine (the
core's CPU time inside libsimavr and the rest: the plant, the protocol in Python).
`realtime_factor_core_bound` is Ts over the core's CPU time per step alone: no host code can make
PIL faster than that on this machine, whatever it does around the emulator.
"""

from __future__ import annotations

import time

import numpy as np

__all__ = ["kappa_runs", "pil_benchmark", "pil_section", "summary_lines", "TARGET_REALTIME_FACTOR"]

TARGET_REALTIME_FACTOR = 20.0   # issue #29: PIL at 20 times real time on fig12
BEFORE_DURATION_S = 2.0         # the pty harness's window (about 6 ms a step on a busy machine)


class _Timed:
    """A SampledController that notes wall and thread CPU time from reset to its last step."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.wall0 = self.cpu0 = self.wall1 = self.cpu1 = 0.0

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def reset(self, measurement, reference) -> None:
        self.inner.reset(measurement, reference)
        self.wall0, self.cpu0 = time.perf_counter(), time.thread_time()

    def step(self, measurement, reference):
        out = self.inner.step(measurement, reference)
        self.wall1, self.cpu1 = time.perf_counter(), time.thread_time()
        return out

    @property
    def wall_s(self) -> float:
        return self.wall1 - self.wall0

    @property
    def cpu_s(self) -> float:
        return self.cpu1 - self.cpu0


def kappa_runs(experiment, backend) -> list[tuple[str, object, "_Timed"]]:
    """Run only the experiment's kappa-law runs with `backend`; (label, trace, timer) each."""
    from kappa.sim import experiment_schema as schema
    from kappa.sim.experiment_run import plans, run_plan

    done = []
    for plan in plans(experiment):
        if not isinstance(plan.controller, schema.KappaLaw):
            continue
        timers: list[_Timed] = []

        def timed_backend(spec, tunables, options, label):
            timers.append(_Timed(backend(spec, tunables, options, label)))
            return timers[-1]

        run = run_plan(plan, experiment, timed_backend)
        done.append((plan.label, run.trace, timers[-1]))
    return done


def _factors(duration_s: float, runs) -> dict:
    wall = sum(t.wall_s for _, _, t in runs)
    cpu = sum(t.cpu_s for _, _, t in runs)
    span = duration_s * len(runs)
    return {"runs": [label for label, _, _ in runs], "duration_s": duration_s,
            "steps": int(sum(len(trace.t) for _, trace, _ in runs)),
            "realtime_factor": round(span / wall, 2), "realtime_factor_cpu": round(span / cpu, 2),
            "wall_s": round(wall, 3), "cpu_s": round(cpu, 3)}


def _process_cpu_s(pid: int) -> float:
    """User + system CPU time of a running process (Linux /proc), 0 where that cannot be read."""
    import os

    try:
        fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return 0.0


def _bit_exact(a, b) -> bool:
    """Every torque, unconstrained torque and ESO estimate of run a equals run b's."""
    return all(np.array_equal(ta.u, tb.u) and all(np.array_equal(ta.extras[k], tb.extras[k])
                                                   for k in ("u_unc", "xh1", "xh2", "xh3"))
               for (_, ta, _), (_, tb, _) in zip(a, b, strict=True))


def pil_benchmark(spec_name: str | None = None, scenario: str = "fig12",
                  before_duration_s: float | None = BEFORE_DURATION_S) -> dict:
    """{"sil": {...}, "pil": {...}}: the kappa runs of `scenario` under SIL and PIL, side by side.
    before_duration_s: the window for the pty harness's PIL (None: leave it out)."""
    from kappa.host.pil import SIM_BAUD, pil_session
    from kappa.host.sil import SilController
    from kappa.sim.experiment import load_experiment

    experiment = load_experiment(scenario, spec=spec_name)
    duration = float(experiment.config.duration)
    sil_backend = lambda s, t, o, label: SilController(s, t, o, label)   # noqa: E731
    warm = experiment.replace(duration=0.1)
    kappa_runs(warm, sil_backend)                                       # build and load the library
    sil_runs = kappa_runs(experiment, sil_backend)
    sil = _factors(duration, sil_runs)

    with pil_session("sim", spec_name=spec_name) as backend:
        kappa_runs(warm, backend)                                       # build, boot, set parameters
        links = [board.serial for board in backend.boards.values()]
        before = [(link.cycles, link.instructions, link.sleep_cycles, link.core_cpu_s) for link in links]
        pil_runs = kappa_runs(experiment, backend)
        after = [(link.cycles, link.instructions, link.sleep_cycles, link.core_cpu_s) for link in links]
    pil = _factors(duration, pil_runs)
    steps = pil["steps"]
    cycles, instructions, asleep, core_cpu = (sum(a[i] - b[i] for a, b in zip(after, before)) for i in range(4))
    ts = float(experiment.config.sample_time)
    pil.update({
        "link": "inproc", "baud": SIM_BAUD, "scenario": scenario,
        "bit_exact_with_sil": _bit_exact(pil_runs, sil_runs),
        "per_step": {"cycles": round(cycles / steps, 1), "instructions": round(instructions / steps, 1),
                     "sleep_cycles": round(asleep / steps, 1), "chip_s": round(cycles / steps / 16e6, 7),
                     "core_cpu_us": round(core_cpu / steps * 1e6, 1),
                     "host_cpu_us": round((pil["cpu_s"] - core_cpu) / steps * 1e6, 1)},
        "emulator_instructions_per_cpu_s": round(instructions / core_cpu) if core_cpu else None,
        "realtime_factor_core_bound": round(ts / (core_cpu / steps), 2) if core_cpu else None,
        "chip_realtime_factor_bound": round(ts / (cycles / steps / 16e6), 2),
        "to_sil": round(pil["realtime_factor"] / sil["realtime_factor"], 4),
        "target": {"realtime_factor_min": TARGET_REALTIME_FACTOR,
                   "met": pil["realtime_factor"] >= TARGET_REALTIME_FACTOR},
    })
    if before_duration_s:
        short = experiment.replace(duration=before_duration_s)
        with pil_session("sim", spec_name=spec_name, link="pty", baud=115200) as backend:
            kappa_runs(warm, backend)
            pids = [board.transport.board.pid for board in backend.boards.values()]
            harness0 = sum(_process_cpu_s(pid) for pid in pids)
            pty_runs = kappa_runs(short, backend)
            harness_cpu = sum(_process_cpu_s(pid) for pid in pids) - harness0
        sil_short = kappa_runs(short, sil_backend)
        before = _factors(before_duration_s, pty_runs)
        short_steps = before["steps"]
        before.update({"link": "pty", "baud": 115200, "bit_exact_with_sil": _bit_exact(pty_runs, sil_short),
                       "host_cpu_us": round(before.pop("cpu_s") / short_steps * 1e6, 1),
                       "harness_cpu_us": round(harness_cpu / short_steps * 1e6, 1)})
        del before["realtime_factor_cpu"]   # the harness works in another process: its CPU is harness_cpu_us
        pil["before"] = before
        pil["speedup_over_before"] = round(pil["realtime_factor"] / pil["before"]["realtime_factor"], 2)
    sil["scenario"] = scenario
    return {"sil": sil, "pil": pil}



def pil_section(spec_name: str | None = None) -> dict:
    """`kappa bench`'s "sil" and "pil" sections; {"pil": {"skipped": why}} where fig12 does not
    run for the spec (another plant: fig12 is the lever arm's experiment)."""
    from kappa.codegen.errors import KappaError

    try:
        return pil_benchmark(spec_name)
    except KappaError as exc:
        reason = str(exc).splitlines()[0]
        return {"sil": {"skipped": reason}, "pil": {"skipped": reason}}


def summary_lines(result: dict) -> list[str]:
    """The bench summary's lines for these sections."""
    pil, sil = result["pil"], result["sil"]
    if "skipped" in pil:
        return [f"pil: skipped: {pil['skipped']}"]
    step = pil["per_step"]
    lines = [f"PIL against SIL ({pil['scenario']}, {', '.join(pil['runs'])}, {pil['duration_s']:g} s, {pil['steps']} steps):",
             f"  SIL               {sil['realtime_factor']:7.2f} x real time ({sil['realtime_factor_cpu']:.1f} x per CPU second)",
             f"  PIL ({pil['link']}, {pil['baud']} baud) {pil['realtime_factor']:7.2f} x real time"
             f" ({pil['realtime_factor_cpu']:.2f} x per CPU second; target >= {pil['target']['realtime_factor_min']:g}:"
             f" {'met' if pil['target']['met'] else 'NOT met'}), bit-exact with SIL: {pil['bit_exact_with_sil']}",
             f"    a round trip: {step['cycles']:.0f} cycles of the chip ({step['instructions']:.0f} instructions,"
             f" {step['sleep_cycles']:.0f} asleep), {step['core_cpu_us']:.0f} us in simavr + {step['host_cpu_us']:.0f} us"
             f" on the host; simavr alone allows {pil['realtime_factor_core_bound']:.1f} x, the chip itself"
             f" {pil['chip_realtime_factor_bound']:.2f} x"]
    if "before" in pil:
        b = pil["before"]
        lines.append(f"  PIL (pty harness, {b['baud']} baud, {b['duration_s']:g} s) {b['realtime_factor']:.2f} x real time"
                     f" ({b['host_cpu_us']:.0f} us host + {b['harness_cpu_us']:.0f} us harness CPU a step):"
                     f" the fast PIL is {pil['speedup_over_before']:.1f} x faster")
    return lines
