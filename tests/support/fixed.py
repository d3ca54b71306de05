"""Shared helpers of the fixed-point tests (no tests here): the default build, random cases, the float64 reference."""

from __future__ import annotations

import math

import numpy as np

from kappa.codegen.fixed import int_model
from kappa.codegen.fixed.backend import SIGNALS, cached_build, signal_formats
from kappa.host.sil import FixedLibrary


def model_feed(build, n: int, seed: int) -> dict:
    """int_model's input feed for n random cases: the 3 states and 5 signals drawn as the
    bench draws them (host.bench_cases.random_boxes), the derived constants at the
    defaults."""
    from kappa.host.bench_cases import random_boxes
    from kappa.codegen.fixed.backend import derived_formats

    design = build.design
    program = design.chosen.program
    rng = np.random.default_rng(seed)
    lo, hi = random_boxes(build)
    ports = [(design.port["state"], e) for e in range(3)] + [(design.port[s], 0) for s in SIGNALS]
    feed = {port: rng.integers(a, b + 1, n) for port, a, b in zip(ports, lo, hi)}
    derived = design.controller.derived_values()
    for e, fmt in enumerate(derived_formats(design, program)):
        feed[(design.port["derived"], e)] = np.full(n, fmt.quantise(float(derived[e])))
    return {k: v for k, v in feed.items() if k in program.input_formats}


def build_and_library(spec, options=None, fixed=None):
    build = cached_build(spec, options, fixed)
    return build, FixedLibrary(build)


def random_tunables(design, n: int, rng: np.random.Generator, include_default: bool = True,
                    corners: bool = True) -> np.ndarray:
    """(n, T) tunable vectors (spec order, float32-representable) over the analysed box."""
    spec = design.spec
    names = design.controller.tunable_names
    rows = np.array([[spec.tunable(t).default for t in names]] * n, dtype=np.float64)
    dims = design.tunable_dims
    for j, t in enumerate(names):
        if t in dims:
            tt = spec.tunable(t)
            if tt.min > 0 and tt.max > 2 * tt.min:
                rows[:, j] = np.exp(rng.uniform(math.log(tt.min), math.log(tt.max), n))
            else:
                rows[:, j] = rng.uniform(tt.min, tt.max, n)
    k = 1 if include_default else 0
    if include_default:
        rows[0] = [spec.tunable(t).default for t in names]
    if corners:
        for c in range(min(2 ** len(dims), n - k)):
            for bit, t in enumerate(dims):
                tt = spec.tunable(t)
                rows[k + c, names.index(t)] = tt.max if (c >> bit) & 1 else tt.min
    rows = rows.astype(np.float32).astype(np.float64)
    for j, t in enumerate(names):  # float32 rounding may step outside [min, max]
        tt = spec.tunable(t)
        rows[:, j] = np.clip(rows[:, j], np.float32(tt.min) if np.float32(tt.min) >= tt.min else
                             np.nextafter(np.float32(tt.min), np.float32(np.inf)),
                             np.float32(tt.max) if np.float32(tt.max) <= tt.max else
                             np.nextafter(np.float32(tt.max), np.float32(-np.inf)))
    return rows


def random_cases(build, n: int, rng: np.random.Generator, corner_fraction: float = 0.1):
    """Integer states (n, 3) in the ESO box and q inputs (n, 5) in their declared ranges,
    with a fraction of cases at the box corners."""
    design = build.design
    program = design.chosen.program
    states = np.zeros((n, 3), dtype=np.int64)
    bounds = []
    for e, f in enumerate(program.state_formats):
        lo, hi = design.state_ranges[e]
        bounds.append((math.ceil(lo * 2.0**f.f), math.floor(hi * 2.0**f.f)))
    sig = {s["name"]: s for s in build.context["signals"]}
    for e, (lo, hi) in enumerate(bounds):
        states[:, e] = rng.integers(lo, hi + 1, n)
    inputs = np.zeros((n, 5), dtype=np.int64)
    for j, name in enumerate(SIGNALS):
        inputs[:, j] = rng.integers(sig[name]["lo_q"], sig[name]["hi_q"] + 1, n)
    m = int(n * corner_fraction)
    for e, (lo, hi) in enumerate(bounds):
        states[:m, e] = np.where(rng.integers(0, 2, m) == 1, hi, lo)
    for j, name in enumerate(SIGNALS):
        inputs[:m, j] = np.where(rng.integers(0, 2, m) == 1, sig[name]["hi_q"], sig[name]["lo_q"])
    return states, inputs


def model_outputs(build, states, inputs, derived) -> np.ndarray:
    """int_model results (N, 8) in the column order of FixedLibrary.batch."""
    design = build.design
    program = design.chosen.program
    feed = {}
    for e in range(3):
        feed[(design.port["state"], e)] = np.asarray(states[:, e], dtype=np.int64)
    for j, name in enumerate(SIGNALS):
        feed[(design.port[name], 0)] = np.asarray(inputs[:, j], dtype=np.int64)
    derived = np.broadcast_to(np.asarray(derived, dtype=np.int64), (len(states), derived.shape[-1]))
    for e in range(derived.shape[1]):
        feed[(design.port["derived"], e)] = derived[:, e]
    outs, _ = int_model.run(program, {k: v for k, v in feed.items() if k in program.input_formats})
    ou = design.out_port
    cols = [(ou["u"], 0), (ou["u_unc"], 0)] + [(ou["estimate"], e) for e in range(3)] + \
        [(ou["state_next"], e) for e in range(3)]
    return np.stack([outs[c] for c in cols], axis=1)


def scales(build) -> np.ndarray:
    """LSB of each batch column (u, u_unc, xh1-3, next x1-3)."""
    ctx = build.context
    fmts = {f["macro"]: f["frac"] for f in ctx["formats"]}
    cols = ["KAPPA_Q_U", "KAPPA_Q_U_UNC", "KAPPA_Q_XH1", "KAPPA_Q_XH2", "KAPPA_Q_XH3",
            "KAPPA_Q_X1", "KAPPA_Q_X2", "KAPPA_Q_X3"]
    return np.array([2.0 ** -fmts[c] for c in cols])


def real_outputs(build, tunables: np.ndarray, states_real: np.ndarray, inputs_real: np.ndarray) -> np.ndarray:
    """float64 spec Function: (N, 8) u, u_unc, estimate, state_next for each case."""
    controller = build.design.controller
    step = controller.step
    n = len(states_real)
    derived = np.array(controller.derived.map(n)(tunables.T)).reshape(-1, n)
    out = step.map(n)(states_real.T, *[inputs_real[:, j].reshape(1, -1) for j in range(5)], derived)
    u, _, nxt, u_unc, est = (np.array(o) for o in out)
    return np.column_stack([u.ravel(), u_unc.ravel(), est.T, nxt.T])


def signal_scales(build) -> np.ndarray:
    fm = signal_formats(build.design, build.design.chosen.program)
    return np.array([2.0 ** -fm[n].f for n in SIGNALS])


def state_scales(build) -> np.ndarray:
    return np.array([f.lsb for f in build.design.chosen.program.state_formats])
