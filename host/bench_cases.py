"""What the AVR step benches run on, for both numerics: recorded inputs, check cases, the data
headers the bench firmwares include, and the integer model's results they are compared with.

- `recorded_inputs`: controller inputs (y, gyro, r, rd, rdd) from a closed-loop run of the Python
  reference controller on the nominal plant; both benches step through them.
- `inputs_header`: bench_inputs.h of firmware/bench (the float step and casadi's): those inputs,
  the tunable defaults and casadi's work sizes.
- `check_cases`, `parameter_sets`, `random_draws` and `data_header`: bench_fixed_data.h of
  firmware/bench_fixed: the same inputs rounded to the Q formats exactly as kappa_step does,
  random states and inputs over the whole box, and the parameter sets the target draws its own
  random cases with (`random_draws` repeats its xorshift draw here).
- `model_outputs`, `model_sequence`: codegen.fixed.int_model on the same integers, what the target
  must give bit for bit.

Building and running the benches is host.bench_avr; the sections of `kappa bench`, host.bench_report.
"""

from __future__ import annotations

import math

import numpy as np

from kappa.codegen import backends, templating
from kappa.codegen.c_format import c_float
from kappa.codegen.controller import Controller, ControllerOptions
from kappa.codegen.fixed import int_model
from kappa.codegen.fixed.backend import SIGNALS, STATE_FIELDS, signal_formats
from kappa.codegen.spec import PlantSpec
from kappa.sim.interfaces import Measurement, ReferenceSample
from kappa.sim.kappa_controller import KappaController

__all__ = ["CHECKS", "RANDOM_CASES", "SAMPLES", "SIGNALS", "check_cases", "data_header", "inputs_header",
           "model_outputs", "model_sequence", "parameter_sets", "random_boxes", "random_draws", "recorded_inputs",
           "to_q"]

SAMPLES = 48

#: check cases over the whole box in the fixed bench (besides the recorded inputs)
CHECKS = 300


# --------------------------------------------------------------------------- recorded inputs
def recorded_inputs(spec: PlantSpec, options: ControllerOptions | None = None, samples: int = SAMPLES,
                    stride: int = 10) -> np.ndarray:
    """(samples, 5) float32 rows y, gyro, r, rd, rdd from a closed loop of the Python controller.

    Reference 0.3 + 0.8 sin(2 pi 0.5 t) from rest at 0: saturated at first, then tracking;
    every `stride`-th control sample is kept. The plant is the spec's nominal model (RK4).
    """
    controller = KappaController(spec, options=options)
    ts = controller.sample_time
    plant = spec.plant_function()
    p = spec.physical_nominal
    x = np.zeros(2)
    w = 2 * math.pi * 0.5
    rows = []
    controller.reset(Measurement(0.0, 0.0, 0.0), ReferenceSample(0.3, 0.8 * w, 0.0))
    for k in range(samples * stride):
        t = k * ts
        ref = ReferenceSample(0.3 + 0.8 * math.sin(w * t), 0.8 * w * math.cos(w * t), -0.8 * w * w * math.sin(w * t))
        meas = Measurement(t, float(x[0]), float(x[1]))
        u = controller.step(meas, ref).torque
        if k % stride == 0:
            rows.append([meas.position, meas.gyro, ref.r, ref.rd, ref.rdd])
        f = lambda xx: np.array(plant(xx, u, 0.0, p)).ravel()  # noqa: E731
        k1 = f(x)
        k2 = f(x + 0.5 * ts * k1)
        k3 = f(x + 0.5 * ts * k2)
        k4 = f(x + ts * k3)
        x = x + ts / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return np.array(rows, dtype=np.float32)


def inputs_header(spec: PlantSpec, options: ControllerOptions | None, inputs: np.ndarray, sizes: dict[str, int]) -> str:
    """bench_inputs.h: the recorded inputs, the tunable defaults and casadi's work sizes (`sizes`:
    arg, res, iw, w, host.bench_avr.casadi_sizes)."""
    controller = Controller(spec, options)
    env = templating.environment()
    return env.get_template("bench_inputs.h.j2").render(
        spec_name=spec.name, spec_hash=spec.hash, options_label=controller.options.label,
        generator_version=backends.GENERATOR_VERSION,
        rows=[", ".join(c_float(v) for v in row) for row in inputs],
        samples=len(inputs),
        tunables=", ".join(c_float(v) for v in controller.tunable_vector()),
        tunable_count=len(controller.tunable_names), derived_count=len(controller.derived_names),
        sizes=sizes,
    )


# --------------------------------------------------------------------------- fixed-point cases
def to_q(x: np.ndarray, frac: int, lo_q: int, hi_q: int) -> np.ndarray:
    """kappa_input_q of the C: round half away from zero, clamped to [lo_q, hi_q]."""
    v = np.asarray(x, dtype=np.float32).astype(np.float64) * 2.0**frac
    q = np.where(v >= 0, np.floor(v + 0.5), -np.floor(-v + 0.5))
    return np.clip(q, lo_q, hi_q).astype(np.int64)


def _c_row(values) -> str:
    return "{" + ", ".join(str(int(v)) for v in values) + "}"


def check_cases(build, n: int, seed: int = 7) -> tuple[np.ndarray, np.ndarray]:
    """Random integer states (n, 3) in the ESO box and q inputs (n, 5) in their ranges."""
    design = build.design
    program = design.chosen.program
    rng = np.random.default_rng(seed)
    states = np.zeros((n, 3), dtype=np.int64)
    for e, f in enumerate(program.state_formats):
        lo, hi = design.state_ranges[e]
        states[:, e] = rng.integers(math.ceil(lo * 2.0**f.f), math.floor(hi * 2.0**f.f) + 1, n)
    sig = {s["name"]: s for s in build.context["signals"]}
    inputs = np.zeros((n, 5), dtype=np.int64)
    for j, name in enumerate(SIGNALS):
        inputs[:, j] = rng.integers(sig[name]["lo_q"], sig[name]["hi_q"] + 1, n)
    # corners of the box among them
    corners = min(n // 4, 64)
    for c in range(corners):
        for e in range(3):
            lo, hi = design.state_ranges[e]
            f = program.state_formats[e]
            states[c, e] = math.ceil(lo * 2.0**f.f) if (c >> e) & 1 else math.floor(hi * 2.0**f.f)
        for j, name in enumerate(SIGNALS):
            inputs[c, j] = sig[name]["lo_q"] if (c >> (3 + j % 3)) & 1 else sig[name]["hi_q"]
    return states, inputs


#: random cases per parameter set drawn on the target (bench_fixed.c `random_cases`)
RANDOM_CASES = 1500
SEED = 2463534242  # bench_fixed.c's bench_seed
SET_TUNABLES = ("prediction_time", "observer_eps", "torque_limit", "control_weight", "sample_time")


def parameter_sets(spec: PlantSpec) -> list[list[tuple[int, float]]]:
    """(id, value) of each parameter set the random cases run with: a middle point with a
    control weight (kappa_w < 1: the product the defaults bypass), the corner of the smallest
    horizon, eps and sample time with the largest weight, then the defaults again."""
    ids = [t.name for t in spec.tunables]
    sets = []
    for where in ("middle", "corner", "default"):
        row = []
        for name in SET_TUNABLES:
            t = spec.tunable(name)
            value = {"middle": t.min + 0.35 * (t.max - t.min),
                     "corner": t.max if name == "control_weight" else t.min + 0.02 * (t.max - t.min),
                     "default": t.default}[where]
            row.append((ids.index(name), float(np.float32(value))))
        sets.append(row)
    return sets


def random_boxes(build) -> tuple[list[int], list[int]]:
    """[lo], [hi] of the 3 states and 5 q inputs the random cases are drawn from."""
    design = build.design
    program = design.chosen.program
    lo, hi = [], []
    for e, f in enumerate(program.state_formats):
        a, b = design.state_ranges[e]
        lo.append(math.ceil(a * 2.0**f.f))
        hi.append(math.floor(b * 2.0**f.f))
    sig = {s["name"]: s for s in build.context["signals"]}
    lo += [sig[n]["lo_q"] for n in SIGNALS]
    hi += [sig[n]["hi_q"] for n in SIGNALS]
    return lo, hi


def random_draws(build, n_sets: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """The states (n_sets * n, 3) and q inputs (n_sets * n, 5) bench_draw gives on the target."""
    lo, hi = random_boxes(build)
    seed = SEED
    out = np.zeros((n_sets * n, 8), dtype=np.int64)
    m32 = 0xFFFFFFFF
    for c in range(n_sets * n):
        for j in range(8):
            span = (hi[j] - lo[j]) & m32
            mask = (1 << span.bit_length()) - 1
            while True:
                seed ^= (seed << 13) & m32
                seed ^= seed >> 17
                seed ^= (seed << 5) & m32
                r = seed & mask
                if r <= span:
                    break
            v = (lo[j] + r) & m32
            out[c, j] = v - (1 << 32) if v >= 1 << 31 else v
    return out[:, :3], out[:, 3:]


def data_header(build, inputs_f: np.ndarray, states: np.ndarray, inputs_q_check: np.ndarray) -> str:
    design = build.design
    ctx = build.context
    sig = {s["name"]: s for s in ctx["signals"]}
    sfmt = signal_formats(design, design.chosen.program)
    q_rows = np.stack([to_q(inputs_f[:, j], sfmt[n].f, sig[n]["lo_q"], sig[n]["hi_q"])
                       for j, n in enumerate(SIGNALS)], axis=1)
    names = design.controller.derived_names
    spec = design.spec
    set_id = [t.name for t in spec.tunables].index("observer_eps")
    t = spec.tunable("observer_eps")
    set_value = 0.5 * (t.default + t.max)
    sets = parameter_sets(spec)
    lo, hi = random_boxes(build)
    lines = [
        "/* bench_fixed_data.h: generated by host/bench_cases.py; recorded inputs and check cases */",
        "#include <avr/pgmspace.h>",
        f"#define BENCH_SAMPLES {len(inputs_f)}",
        f"#define BENCH_CHECKS {len(states)}",
        f"#define BENCH_DERIVED_COUNT {len(names)}",
        f"#define BENCH_Y0 {c_float(inputs_f[0, 0])}",
        f"#define BENCH_SET_ID {set_id}",
        f"#define BENCH_SET_VALUE {c_float(set_value)}",
        "#define BENCH_DERIVED_GET(d, x) do { " + " ".join(f"(d)[{e}] = (int32_t)(x).{n};" for e, n in enumerate(names))
        + " } while (0)",
        "#define BENCH_STATE_GET(s, x) do { " + " ".join(f"(s)[{e}] = (int32_t)(x).{f};" for e, f in enumerate(STATE_FIELDS))
        + " } while (0)",
        "#define BENCH_STATE_PUT(x, s) do { " + " ".join(
            f"(x).{f} = ({ctx['state'][e]['ctype']})(s)[{e}];" for e, f in enumerate(STATE_FIELDS)) + " } while (0)",
        "static const kappa_input_q_t bench_inputs_q[BENCH_SAMPLES] PROGMEM = {",
        *[f"    {_c_row(r)}," for r in q_rows],
        "};",
        "static const kappa_input_t bench_inputs_f[BENCH_SAMPLES] PROGMEM = {",
        *["    {" + ", ".join(c_float(v) for v in r) + "}," for r in inputs_f],
        "};",
        "static const int32_t bench_check_state[BENCH_CHECKS][3] PROGMEM = {",
        *[f"    {{{', '.join(f'{int(v)}L' for v in r)}}}," for r in states],
        "};",
        "static const kappa_input_q_t bench_check_inputs[BENCH_CHECKS] PROGMEM = {",
        *[f"    {_c_row(r)}," for r in inputs_q_check],
        "};",
        f"#define BENCH_RANDOM {RANDOM_CASES}",
        f"#define BENCH_RANDOM_SETS {len(sets)}",
        f"#define BENCH_SET_SIZE {len(sets[0])}",
        "typedef struct { uint8_t id; float value; } bench_set_t;",
        "static const bench_set_t bench_sets[BENCH_RANDOM_SETS][BENCH_SET_SIZE] = {",
        *["    {" + ", ".join(f"{{{i}, {c_float(v)}}}" for i, v in row) + "}," for row in sets],
        "};",
        "static const int32_t bench_random_lo[8] = {" + ", ".join(f"{v}L" for v in lo) + "};",
        "static const int32_t bench_random_hi[8] = {" + ", ".join(f"{v}L" for v in hi) + "};",
    ]
    return "\n".join(lines) + "\n", q_rows


def model_outputs(build, states: np.ndarray, inputs_q: np.ndarray, derived: np.ndarray) -> np.ndarray:
    """int_model results (N, 8) as the bench writes them: u, u_unc, xh1-3, next state x1-3."""
    design = build.design
    program = design.chosen.program
    n = len(states)
    feed = {}
    for e in range(3):
        feed[(design.port["state"], e)] = states[:, e]
    for j, name in enumerate(SIGNALS):
        feed[(design.port[name], 0)] = inputs_q[:, j]
    for e in range(len(design.controller.derived_names)):
        feed[(design.port["derived"], e)] = np.full(n, int(derived[e]), dtype=np.int64)
    outs, _ = int_model.run(program, {k: v for k, v in feed.items() if k in program.input_formats})
    ou = design.out_port
    cols = [(ou["u"], 0), (ou["u_unc"], 0)] + [(ou["estimate"], e) for e in range(3)] + \
           [(ou["state_next"], e) for e in range(3)]
    return np.stack([outs[c] for c in cols], axis=1)


def model_sequence(build, y0_state: np.ndarray, inputs_q: np.ndarray, derived: np.ndarray) -> np.ndarray:
    rows = []
    state = np.asarray(y0_state, dtype=np.int64).reshape(1, 3)
    for q in inputs_q:
        r = model_outputs(build, state, q.reshape(1, 5), derived)[0]
        rows.append(r)
        state = r[5:8].reshape(1, 3)
    return np.array(rows)


# --------------------------------------------------------------------------- closed loops of the experiments
#: the experiments whose kappa runs give the worst-case benches their recorded inputs
WORST_CASE_EXPERIMENTS = ("fig12", "fig13", "fig4")


def experiment_cases(name: str, numeric: str = "float", max_runs: int | None = None) -> dict[str, np.ndarray]:
    """The step's cases in the closed loops of one experiment (sim/experiments/paper/NAME.toml):
    for every kappa run with the default controller options (the generated C the bench
    firmwares hold), the ESO state before each step and the step's inputs (y, gyro, r, rd, rdd),
    recorded from the generated C itself in SIL (host.sil, bit for bit the target's results).

    Returns {"spec": the experiment's spec name, "states": (N, 3) float32, "inputs": (N, 5) float32, "run": (N,) int run index,
    "labels": run labels}. Runs with other tunables than the defaults keep them: the bench
    steps every case with the default derived constants (its cycles are of that step; the
    state and inputs are what a real loop fed it). `numeric` "fixed" is not recorded here:
    the fixed bench quantises these float cases (bench_cases.to_q) and replays them.
    """
    from kappa.host.sil import SilController
    from kappa.sim import experiment_schema as schema
    from kappa.sim.experiment import load_experiment
    from kappa.sim.experiment_run import kappa_options, plans, run_plan

    experiment = load_experiment(name)
    default = ControllerOptions().validate().label
    states, inputs, runs, labels = [], [], [], []

    class Recording(SilController):
        def step(self, measurement, reference):
            states.append(np.frombuffer(bytes(self.state), dtype=np.float32, count=3).copy())
            gyro = measurement.gyro if measurement.gyro is not None else 0.0
            inputs.append(np.array([measurement.position, gyro, reference.r, reference.rd, reference.rdd],
                                   dtype=np.float32))
            runs.append(len(labels))
            return super().step(measurement, reference)

    for plan in plans(experiment):
        c = plan.controller
        if not isinstance(c, schema.KappaLaw) or c.implementation not in ("auto", "float_c"):
            continue
        if kappa_options(c.options).validate().label != default:
            continue
        run_plan(plan, experiment, lambda s, t, o, label: Recording(s, t, o, label, numeric=numeric))
        labels.append(plan.label)
        if max_runs is not None and len(labels) >= max_runs:
            break
    return {"spec": experiment.spec.name, "states": np.array(states, dtype=np.float32).reshape(-1, 3),
            "inputs": np.array(inputs, dtype=np.float32).reshape(-1, 5),
            "run": np.array(runs, dtype=np.int64), "labels": labels}
