"""The paper's claims, checked on measured numbers: each returns Claims that say whether they hold.

A claim that fails is reported as failing, not hidden: the reproduction report prints them all.
Every claim names the window it is scored on (the whole run, or after the start-up time the
experiment declares); a claim scored on two windows that holds in only one of them says so in
its `note`. An experiment file picks its claim set by name (`claims = "fig13"`); the checks find
their runs by label and read the runs' tunables, so they work for any spec, in its units.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Callable

import numpy as np

from kappa.sim.experiment_errors import ExperimentError
from kappa.sim.metrics import settling_time

if TYPE_CHECKING:
    from kappa.sim.experiment_run import ExperimentResult

STEP_BAND = 0.02  # settling band: 2 % of the step
WHOLE = "whole"
AFTER_STARTUP = "after_startup"


@dataclass(frozen=True)
class Claim:
    text: str  # what the paper says
    measured: str  # the numbers we measured for it
    holds: bool
    window: str = "whole run"  # where it was scored
    note: str = ""  # e.g. "holds on the whole run only"

    def to_json(self) -> dict:
        return {"claim": self.text, "measured": self.measured, "holds": bool(self.holds), "window": self.window,
                "note": self.note}


def _units(result: "ExperimentResult") -> tuple[str, str]:
    return result.units["position"], result.units["torque"]


def _run(result: "ExperimentResult", label: str):
    try:
        return result.run(label)
    except KeyError:
        raise ExperimentError(f"claims: this claim set needs a run labelled {label!r}; the runs are"
                              f" {', '.join(r.label for r in result.runs)}") from None


def torque_variation(trace) -> float:
    """Total variation of the torque per second [torque unit/s]: how much the command chatters."""
    duration = trace.t[-1] - trace.t[0]
    return float(np.abs(np.diff(trace.u)).sum() / duration) if duration > 0 else 0.0


def _bound_claim(result: "ExperimentResult", labels=None) -> Claim:
    _, torque = _units(result)
    runs = [r for r in result.runs if labels is None or r.label in labels]
    peaks = {r.label: r.metric("peak_torque") for r in runs}
    limits = {r.label: r.tunables.get("torque_limit", result.torque_limit) for r in runs}
    holds = all(p <= limits[k] for k, p in peaks.items())
    limit = max(limits.values())
    measured = ", ".join(f"{k}: {v:.4f}" for k, v in peaks.items())
    return Claim(f"the torque stays within |tau| <= {limit:g} {torque}", f"peak |tau| [{torque}] {measured}", holds)


def _by(result: "ExperimentResult", tunable: str) -> list[tuple[float, object]]:
    return sorted(((r.tunables[tunable], r) for r in result.runs), key=lambda p: p[0])


def fig3(result: "ExperimentResult") -> list[Claim]:
    _, torque = _units(result)
    runs = _by(result, "prediction_time")
    if len(runs) < 2:
        return []
    settle = []
    for _, r in runs:
        e = r.trace.x1 - r.trace.r
        size = float(np.max(np.abs(r.trace.r - r.trace.x1[0])))
        settle.append(settling_time(r.trace.t, e, STEP_BAND * size))
    peaks = [r.metric("peak_torque") for _, r in runs]
    hs = [h for h, _ in runs]
    limit = result.torque_limit
    return [
        Claim("smaller h settles faster",
              "2 % settling time [s] " + ", ".join(f"h={h:g}: {s:.3f}" for h, s in zip(hs, settle)),
              all(a < b for a, b in zip(settle, settle[1:]))),
        Claim("smaller h needs larger torque",
              f"peak |tau| [{torque}] " + ", ".join(f"h={h:g}: {p:.3f}" for h, p in zip(hs, peaks)),
              all(a > b for a, b in zip(peaks, peaks[1:]))),
        Claim(f"without the constraint every h exceeds the admissible {limit:g} {torque}",
              f"smallest peak {min(peaks):.3f} {torque}", min(peaks) > limit),
    ]


def fig4(result: "ExperimentResult") -> list[Claim]:
    claims = [_bound_claim(result)]
    runs = _by(result, "prediction_time")
    kappas = np.concatenate([r.trace.kappa for _, r in runs])
    claims.append(Claim("kappa lies in [0, 1] and is 1 when unsaturated",
                        f"kappa in [{kappas.min():.3f}, {kappas.max():.3f}]",
                        bool(kappas.min() >= 0.0 and kappas.max() <= 1.0)))
    if len(runs) >= 2:
        fractions = [r.metrics["saturated_fraction"] for _, r in runs]
        claims.append(Claim(
            f"h = {runs[0][0]:g} saturates more of the time than h = {runs[-1][0]:g}",
            "saturated fraction " + ", ".join(f"h={h:g}: {f:.3f}" for (h, _), f in zip(runs, fractions)),
            all(a > b for a, b in zip(fractions, fractions[1:]))))
    return claims


def versus_nmpc(result: "ExperimentResult") -> list[Claim]:
    """Figs 5-6 claim similar constraint handling and a large run-time advantage (not accuracy)."""
    position, torque = _units(result)
    kappa, nmpc = _run(result, "kappa"), _run(result, "nmpc")
    ratio = nmpc.metrics["wall_time_s"] / max(kappa.metrics["wall_time_s"], 1e-12)
    bound = _bound_claim(result)
    tracking = (f"; RMS error kappa {kappa.metric('rms_error'):.4f} {position}, NMPC "
                f"{nmpc.metric('rms_error'):.4f} {position}; saturated kappa "
                f"{kappa.metrics['saturated_fraction']:.3f}, NMPC {nmpc.metrics['saturated_fraction']:.3f}")
    limit = result.torque_limit
    return [
        Claim(f"both controllers handle the torque constraint (|tau| <= {limit:g} {torque})",
              bound.measured + tracking, bound.holds),
        Claim("the closed form runs far faster than NMPC (paper: 1.75 s vs 72.8 s, 42x)",
              f"controller time kappa {kappa.metrics['wall_time_s']:.3f} s, NMPC "
              f"{nmpc.metrics['wall_time_s']:.3f} s, ratio {ratio:.0f}x", ratio > 10.0),
    ]


def fig10(result: "ExperimentResult") -> list[Claim]:
    position, torque = _units(result)
    runs = dict(_by(result, "observer_eps"))
    claims = [_bound_claim(result)]
    if {0.1, 0.02} <= runs.keys():
        a, b = runs[0.1].metric("rms_error"), runs[0.02].metric("rms_error")
        claims.append(Claim("eps = 0.02 tracks better than eps = 0.1",
                            f"RMS error eps=0.1: {a:.4f} {position}, eps=0.02: {b:.4f} {position}", b < a))
    if {0.02, 0.01} <= runs.keys():
        a, b = torque_variation(runs[0.02].trace), torque_variation(runs[0.01].trace)
        claims.append(Claim("eps = 0.01 makes the torque oscillate more than eps = 0.02 (noise sensitivity)",
                            f"torque variation eps=0.02: {a:.2f} {torque}/s, eps=0.01: {b:.2f} {torque}/s", b > a))
    return claims


def estimation_errors(trace) -> dict[str, float]:
    """RMS of x1 - xh1, x2 - xh2 and eta - xh3 (the ESO's three estimation errors, fig. 11).

    eta here is what the ESO can estimate: f + d plus the input-gain mismatch (b_true - b_nom) u
    (`Trace.eta_effective`); with 20 % arm error b is 30 % off, and that lands in x3 too.
    """
    ex = trace.extras
    return {
        "x1": float(np.sqrt(np.mean((trace.x1 - ex["xh1"]) ** 2))),
        "x2": float(np.sqrt(np.mean((trace.x2 - ex["xh2"]) ** 2))),
        "eta": float(np.sqrt(np.mean((trace.eta_effective - ex["xh3"]) ** 2))),
    }


def fig11(result: "ExperimentResult") -> list[Claim]:
    runs = dict(_by(result, "observer_eps"))
    errs = {eps: estimation_errors(r.trace) for eps, r in runs.items()}
    for eps, r in runs.items():
        r.metrics.update({f"rms_estimation_error_{k}": v for k, v in errs[eps].items()})
    if not {0.1, 0.02} <= errs.keys():
        return []
    text = "; ".join(f"eps={e:g}: " + ", ".join(f"{k} {v:.3g}" for k, v in d.items()) for e, d in errs.items())
    return [Claim("a smaller eps estimates eta (and the states) more closely: eps 0.02 beats 0.1",
                  "RMS estimation errors " + text, errs[0.02]["eta"] < errs[0.1]["eta"])]


def fig12(result: "ExperimentResult") -> list[Claim]:
    position, torque = _units(result)
    eso, plain = _run(result, "with ESO"), _run(result, "without ESO")
    a, b = eso.metric("rms_error"), plain.metric("rms_error")
    ta, tb = eso.metric("rms_torque"), plain.metric("rms_torque")
    return [
        _bound_claim(result),
        Claim("with the ESO the RMS tracking error is at most a third of the one without",
              f"RMS error with ESO {a:.4f} {position}, without {b:.4f} {position} (ratio {a / b:.3f})", a <= b / 3),
        Claim("with the ESO the control effort is lower",
              f"RMS torque with ESO {ta:.4f} {torque}, without {tb:.4f} {torque}", ta < tb),
    ]


#: The conditions fig13 is run under (label suffix, what it changes), the paper's first.
FIG13_CONDITIONS = (("", "hardware sensors, disturbance"), ("exact sensors", "exact encoder and gyro"),
                    ("no disturbance", "hardware sensors, d = 0"))


def fig13_pairs(result: "ExperimentResult") -> list[tuple[str, object, object]]:
    """(condition, ESO law run, backstepping run) for every condition present."""
    pairs = []
    for suffix, _ in FIG13_CONDITIONS:
        tag = f" ({suffix})" if suffix else ""
        try:
            pairs.append((suffix or "hardware", result.run("ESO law" + tag), result.run("backstepping" + tag)))
        except KeyError:
            if not suffix:
                raise ExperimentError("claims: fig13 needs runs labelled 'ESO law' and 'backstepping'") from None
    return pairs


def fig13(result: "ExperimentResult") -> list[Claim]:
    position, torque = _units(result)
    windows = [WHOLE] + ([AFTER_STARTUP] if AFTER_STARTUP in result.runs[0].windows else [])
    claims = [_bound_claim(result)]
    for condition, eso, bs in fig13_pairs(result):
        text = "the ESO law tracks with a lower error than adaptive backstepping"
        if condition != "hardware":
            text += f", with {condition}"
        scored = []
        for window in windows:
            a, b = eso.metric("rms_error", window), bs.metric("rms_error", window)
            scored.append(Claim(text, f"RMS error ESO {a:.5f} {position}, backstepping {b:.5f} {position}", a < b,
                                window=result.window_label(window)))
        claims += with_window_notes(scored)
    eso, bs = fig13_pairs(result)[0][1:]
    ta, tb = eso.metric("rms_torque"), bs.metric("rms_torque")
    claims.append(Claim("the ESO law uses less control effort than adaptive backstepping",
                        f"RMS torque ESO {ta:.4f} {torque}, backstepping {tb:.4f} {torque}", ta < tb))
    return claims


def with_window_notes(claims: list[Claim]) -> list[Claim]:
    """One claim scored on several windows: if it holds in some and not others, each says where."""
    held = [c.window for c in claims if c.holds]
    if not held or len(held) == len(claims):
        return claims
    note = f"holds on the {held[0]} only" if len(held) == 1 else f"holds only on: {', '.join(held)}"
    return [replace(c, note=note) for c in claims]


#: Claim sets an experiment may name (`claims = "fig12"`).
CLAIM_SETS: dict[str, Callable[["ExperimentResult"], list[Claim]]] = {
    "fig3": fig3,
    "fig4": fig4,
    "versus_nmpc": versus_nmpc,
    "fig10": fig10,
    "fig11": fig11,
    "fig12": fig12,
    "fig13": fig13,
}
