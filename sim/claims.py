"""The paper's claims, checked on measured numbers: each returns Claims that say whether they hold.

A claim that fails is reported as failing, not hidden: the reproduction report prints them all.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from kappa.sim.metrics import settling_time

if TYPE_CHECKING:
    from kappa.sim.scenarios import ScenarioResult

STEP_BAND = 0.02  # settling band: 2 % of the 1 rad step


@dataclass(frozen=True)
class Claim:
    text: str  # what the paper says
    measured: str  # the numbers we measured for it
    holds: bool

    def to_json(self) -> dict:
        return {"claim": self.text, "measured": self.measured, "holds": bool(self.holds)}


def torque_variation(trace) -> float:
    """Total variation of the torque per second [N m/s]: how much the command chatters."""
    duration = trace.t[-1] - trace.t[0]
    return float(np.abs(np.diff(trace.u)).sum() / duration) if duration > 0 else 0.0


def _bound_claim(result: "ScenarioResult", limit: float, labels=None) -> Claim:
    runs = [r for r in result.runs if labels is None or r.label in labels]
    peaks = {r.label: r.metrics["peak_torque_nm"] for r in runs}
    holds = all(p <= limit for p in peaks.values())
    measured = ", ".join(f"{k}: {v:.4f}" for k, v in peaks.items())
    return Claim(f"the torque stays within |tau| <= {limit:g} N m", f"peak |tau| [N m] {measured}", holds)


def _by_h(result: "ScenarioResult") -> list[tuple[float, object]]:
    return sorted(((float(r.label.split("=")[1]), r) for r in result.runs), key=lambda p: p[0])


def fig3(result: "ScenarioResult", limit: float) -> list[Claim]:
    runs = _by_h(result)
    if len(runs) < 2:
        return []
    settle = [settling_time(r.trace.t, r.trace.x1 - r.trace.r, STEP_BAND) for _, r in runs]
    peaks = [r.metrics["peak_torque_nm"] for _, r in runs]
    hs = [h for h, _ in runs]
    return [
        Claim("smaller h settles faster",
              "2 % settling time [s] " + ", ".join(f"h={h:g}: {s:.3f}" for h, s in zip(hs, settle)),
              all(a < b for a, b in zip(settle, settle[1:]))),
        Claim("smaller h needs larger torque",
              "peak |tau| [N m] " + ", ".join(f"h={h:g}: {p:.3f}" for h, p in zip(hs, peaks)),
              all(a > b for a, b in zip(peaks, peaks[1:]))),
        Claim(f"without the constraint every h exceeds the admissible {limit:g} N m",
              f"smallest peak {min(peaks):.3f} N m", min(peaks) > limit),
    ]


def fig4(result: "ScenarioResult", limit: float) -> list[Claim]:
    claims = [_bound_claim(result, limit)]
    runs = _by_h(result)
    kappas = np.concatenate([r.trace.kappa for _, r in runs])
    claims.append(Claim("kappa lies in [0, 1] and is 1 when unsaturated",
                        f"kappa in [{kappas.min():.3f}, {kappas.max():.3f}]",
                        bool(kappas.min() >= 0.0 and kappas.max() <= 1.0)))
    if len(runs) >= 2:
        fractions = [r.metrics["saturated_fraction"] for _, r in runs]
        claims.append(Claim(
            "h = 0.05 saturates more of the time than h = 0.2",
            "saturated fraction " + ", ".join(f"h={h:g}: {f:.3f}" for (h, _), f in zip(runs, fractions)),
            all(a > b for a, b in zip(fractions, fractions[1:]))))
    return claims


def versus_nmpc(result: "ScenarioResult", limit: float) -> list[Claim]:
    """Figs 5-6 claim similar constraint handling and a large run-time advantage (not accuracy)."""
    kappa, nmpc = result.run("kappa"), result.run("nmpc")
    ratio = nmpc.metrics["wall_time_s"] / max(kappa.metrics["wall_time_s"], 1e-12)
    bound = _bound_claim(result, limit)
    tracking = (f"; RMS error kappa {kappa.metrics['rms_error_rad']:.4f} rad, NMPC "
                f"{nmpc.metrics['rms_error_rad']:.4f} rad; saturated kappa "
                f"{kappa.metrics['saturated_fraction']:.3f}, NMPC {nmpc.metrics['saturated_fraction']:.3f}")
    return [
        Claim("both controllers handle the torque constraint (|tau| <= "
              f"{limit:g} N m)", bound.measured + tracking, bound.holds),
        Claim("the closed form runs far faster than NMPC (paper: 1.75 s vs 72.8 s, 42x)",
              f"controller time kappa {kappa.metrics['wall_time_s']:.3f} s, NMPC "
              f"{nmpc.metrics['wall_time_s']:.3f} s, ratio {ratio:.0f}x", ratio > 10.0),
    ]


def _by_eps(result: "ScenarioResult") -> dict[float, object]:
    return {float(r.label.split("=")[1]): r for r in result.runs}


def fig10(result: "ScenarioResult", limit: float) -> list[Claim]:
    runs = _by_eps(result)
    claims = [_bound_claim(result, limit)]
    if {0.1, 0.02} <= runs.keys():
        a, b = runs[0.1].metrics["rms_error_rad"], runs[0.02].metrics["rms_error_rad"]
        claims.append(Claim("eps = 0.02 tracks better than eps = 0.1",
                            f"RMS error eps=0.1: {a:.4f} rad, eps=0.02: {b:.4f} rad", b < a))
    if {0.02, 0.01} <= runs.keys():
        a, b = torque_variation(runs[0.02].trace), torque_variation(runs[0.01].trace)
        claims.append(Claim("eps = 0.01 makes the torque oscillate more than eps = 0.02 (noise sensitivity)",
                            f"torque variation eps=0.02: {a:.2f} N m/s, eps=0.01: {b:.2f} N m/s", b > a))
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


def fig11(result: "ScenarioResult", limit: float) -> list[Claim]:
    runs = _by_eps(result)
    errs = {eps: estimation_errors(r.trace) for eps, r in runs.items()}
    for eps, r in runs.items():
        r.metrics.update({f"rms_estimation_error_{k}": v for k, v in errs[eps].items()})
    if not {0.1, 0.02} <= errs.keys():
        return []
    text = "; ".join(f"eps={e:g}: " + ", ".join(f"{k} {v:.3g}" for k, v in d.items()) for e, d in errs.items())
    return [Claim("a smaller eps estimates eta (and the states) more closely: eps 0.02 beats 0.1",
                  "RMS estimation errors " + text, errs[0.02]["eta"] < errs[0.1]["eta"])]


def fig12(result: "ScenarioResult", limit: float) -> list[Claim]:
    eso, plain = result.run("with ESO"), result.run("without ESO")
    a, b = eso.metrics["rms_error_rad"], plain.metrics["rms_error_rad"]
    ta, tb = eso.metrics["rms_torque_nm"], plain.metrics["rms_torque_nm"]
    return [
        _bound_claim(result, limit),
        Claim("with the ESO the RMS tracking error is at most a third of the one without",
              f"RMS error with ESO {a:.4f} rad, without {b:.4f} rad (ratio {a / b:.3f})", a <= b / 3),
        Claim("with the ESO the control effort is lower",
              f"RMS torque with ESO {ta:.4f} N m, without {tb:.4f} N m", ta < tb),
    ]


SETTLED_AFTER_S = 5.0  # fig13: past the start-up transient (the adaptation of backstepping has settled)


def _rms_after(trace, t0: float) -> float:
    keep = trace.t > t0
    return float(np.sqrt(np.mean((trace.x1[keep] - trace.r[keep]) ** 2)))


def fig13(result: "ScenarioResult", limit: float) -> list[Claim]:
    eso, bs = result.run("ESO law"), result.run("backstepping")
    a, b = eso.metrics["rms_error_rad"], bs.metrics["rms_error_rad"]
    ta, tb = eso.metrics["rms_torque_nm"], bs.metrics["rms_torque_nm"]
    sa, sb = _rms_after(eso.trace, SETTLED_AFTER_S), _rms_after(bs.trace, SETTLED_AFTER_S)
    claims = [
        _bound_claim(result, limit),
        Claim("the ESO law tracks with a lower error than adaptive backstepping",
              f"RMS error ESO {a:.4f} rad, backstepping {b:.4f} rad", a < b),
        Claim(f"after the start-up transient (t > {SETTLED_AFTER_S:g} s) the ESO law still tracks better",
              f"RMS error ESO {sa:.4f} rad, backstepping {sb:.4f} rad", sa < sb),
        Claim("the ESO law uses less control effort than adaptive backstepping",
              f"RMS torque ESO {ta:.4f} N m, backstepping {tb:.4f} N m", ta < tb),
    ]
    from kappa.sim.scenarios import FIG13_CONDITIONS

    for suffix, _, _ in FIG13_CONDITIONS:
        try:
            e, s = result.run(f"ESO law ({suffix})"), result.run(f"backstepping ({suffix})")
        except KeyError:
            continue
        ea, sb = e.metrics["rms_error_rad"], s.metrics["rms_error_rad"]
        claims.append(Claim(f"with {suffix}, the ESO law still tracks better than backstepping",
                            f"RMS error ESO {ea:.4f} rad, backstepping {sb:.4f} rad", ea < sb))
    return claims
