"""The paper's claims as numbers: error dynamics of eq. 14 and each scenario's claims.

Scenario runs are shared per module (they take a few seconds each); every test asserts on
measured numbers, never on stored results.
"""

import numpy as np
import pytest
import scipy.integrate

from kappa.codegen.controller import Controller
from kappa.sim import claims as claim_checks
from kappa.sim.metrics import fit_error_dynamics
from kappa.sim.scenarios import SCENARIOS, run_scenario

pytestmark = pytest.mark.slow

TORQUE_LIMIT = 0.98


@pytest.fixture(scope="module")
def results():
    cache = {}

    def get(name):
        if name not in cache:
            cache[name] = run_scenario(name)
        return cache[name]

    return get


def continuous_closed_loop_error(spec, h, t_end):
    """The continuous law of eq. 12 with the exact f, integrated by solve_ivp (rtol 1e-11)."""
    law = Controller(spec).law_unconstrained
    plant = spec.plant_function()
    f = spec.drift

    import casadi as ca
    f_fn = ca.Function("f", [spec.position, spec.velocity, spec.physical_symbols], [f])
    p = spec.physical_nominal

    def rhs(t, x):
        eta = float(f_fn(x[0], x[1], p))
        u = float(law(x[0], x[1], eta, 1.0, 0.0, 0.0, h))
        return np.array(plant(x, u, 0.0, p)).ravel()

    t = np.linspace(0.0, t_end, 4001)
    sol = scipy.integrate.solve_ivp(rhs, (0, t_end), [0.0, 0.0], t_eval=t, rtol=1e-11, atol=1e-13)
    return t, sol.y[0] - 1.0


@pytest.mark.parametrize("h", [0.05, 0.2, 0.4])
def test_continuous_error_dynamics_are_eq14(spec, h):
    """e'' + (2/h) e' + (2/h^2) e = 0: poles (-1 +- j)/h, so sigma = wd = 1/h (within 2 %)."""
    t, e = continuous_closed_loop_error(spec, h, 6 * h)
    sigma, wd = fit_error_dynamics(t, e)
    assert sigma == pytest.approx(1 / h, rel=0.02)
    assert wd == pytest.approx(1 / h, rel=0.02)


@pytest.mark.parametrize("h", [0.05, 0.2, 0.4])
def test_sampled_error_dynamics_approach_eq14(spec, h):
    """The sampled loop at 1 ms (the fastest allowed) with the exact model: within 2 % too."""
    from kappa.sim.baselines import ModelBasedLaw
    from kappa.sim.plant import PlantModel
    from kappa.sim.references import make_reference
    from kappa.sim.sensors import SensorSuite
    from kappa.sim.simulate import simulate

    law = ModelBasedLaw(spec, {"prediction_time": h, "sample_time": 0.001}, mode="unconstrained")
    trace = simulate(law, PlantModel(spec), make_reference("step", amplitude=1.0), 6 * h, SensorSuite.exact())
    sigma, wd = fit_error_dynamics(trace.t, trace.x1 - trace.r)
    assert sigma == pytest.approx(1 / h, rel=0.02)
    assert wd == pytest.approx(1 / h, rel=0.02)


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_torque_bound_holds_in_every_scenario(results, name):
    result = results(name)
    for run in result.runs:
        if name == "fig3":  # the unconstrained law: the paper's point is that it exceeds the bound
            continue
        assert np.all(np.abs(run.trace.u) <= TORQUE_LIMIT), run.label
        assert np.all((run.trace.kappa >= 0) & (run.trace.kappa <= 1)), run.label


def claim(result, fragment):
    matches = [c for c in result.claims if fragment in c.text]
    assert len(matches) == 1, [c.text for c in result.claims]
    return matches[0]


def test_fig3_smaller_h_settles_faster_with_more_torque(results):
    r = results("fig3")
    assert claim(r, "settles faster").holds, claim(r, "settles faster").measured
    assert claim(r, "larger torque").holds
    # The paper says every h exceeds 0.98 N m. With a 1 rad step from rest the initial demand is
    # 2 I_o / h^2 - G(0) = 0.096 N m at h = 0.4, so here it does not: the report says so.
    peaks = {run.label: run.metrics["peak_torque_nm"] for run in r.runs}
    assert peaks["h=0.05"] > TORQUE_LIMIT > peaks["h=0.4"]
    assert claim(r, "exceeds the admissible").holds is False


def test_fig4_small_h_saturates_more(results):
    r = results("fig4")
    assert claim(r, "saturates more").holds, claim(r, "saturates more").measured
    assert r.run("h=0.05").metrics["saturated_fraction"] > r.run("h=0.2").metrics["saturated_fraction"]


@pytest.mark.parametrize("name", ["fig5", "fig6"])
def test_fig5_fig6_both_respect_the_bound(results, name):
    r = results(name)
    assert claim(r, "handle the torque constraint").holds
    assert {run.label for run in r.runs} == {"kappa", "nmpc"}


def test_fig12_eso_error_at_most_a_third(results):
    r = results("fig12")
    with_eso, without = r.run("with ESO").metrics, r.run("without ESO").metrics
    assert with_eso["rms_error_rad"] <= without["rms_error_rad"] / 3
    assert claim(r, "at most a third").holds


def test_fig13_scores_each_condition_on_both_windows(results):
    """Whole run and after start-up (t >= 2 s), side by side, for the three conditions. With the
    2 s window backstepping tracks better in all three (the issue's numbers: hardware 0.00246 vs
    0.00504 rad, exact sensors 0.00173 vs 0.00508, no disturbance 0.00245 vs 0.00504); over the
    whole run the ESO law does, so each claim says it holds on the whole run only."""
    r = results("fig13")
    tracking = [c for c in r.claims if "lower error" in c.text]
    assert [c.window for c in tracking] == ["whole run", "after start-up, t >= 2 s"] * 3
    assert [c.holds for c in tracking] == [True, False] * 3
    assert all(c.note == "holds on the whole run only" for c in tracking)
    expected = {"ESO law": 0.00504, "backstepping": 0.00246, "ESO law (exact sensors)": 0.00508,
                "backstepping (exact sensors)": 0.00173, "ESO law (no disturbance)": 0.00504,
                "backstepping (no disturbance)": 0.00245}
    for label, rms in expected.items():
        run = r.run(label)
        keep = run.trace.t >= 2.0
        independent = float(np.sqrt(np.mean((run.trace.x1[keep] - run.trace.r[keep]) ** 2)))
        assert run.metric("rms_error", "after_startup") == pytest.approx(independent, rel=1e-12)
        assert independent == pytest.approx(rms, abs=5e-6), label  # the three digits
    c = claim(r, "less control effort")
    assert "ESO" in c.measured and "backstepping" in c.measured and c.window == "whole run"


def test_claims_can_fail():
    """The checks are not foregone: reversed numbers make them fail."""
    class FakeRun:
        def __init__(self, label, rms, torque):
            self.label, self.tunables = label, {"torque_limit": TORQUE_LIMIT}
            self.values = {"rms_error": rms, "rms_torque": torque, "peak_torque": 0.5}

        def metric(self, base, window="whole"):
            return self.values[base]

    class FakeResult:
        units = {"position": "rad", "velocity": "rad/s", "torque": "N m"}
        torque_limit = TORQUE_LIMIT

        def __init__(self, runs):
            self.runs = runs

        def run(self, label):
            return next(r for r in self.runs if r.label == label)

    bad = FakeResult([FakeRun("with ESO", 0.1, 0.5), FakeRun("without ESO", 0.2, 0.4)])
    checked = claim_checks.fig12(bad)
    assert [c.holds for c in checked] == [True, False, False]
    over = FakeResult([FakeRun("with ESO", 0.01, 0.5), FakeRun("without ESO", 0.2, 0.6)])
    over.runs[0].values["peak_torque"] = 1.2
    assert claim_checks.fig12(over)[0].holds is False


def test_window_notes_say_where_a_claim_holds():
    both = [claim_checks.Claim("x", "", True, "whole run"), claim_checks.Claim("x", "", True, "after start-up")]
    assert [c.note for c in claim_checks.with_window_notes(both)] == ["", ""]
    split = [claim_checks.Claim("x", "", False, "whole run"), claim_checks.Claim("x", "", True, "after start-up")]
    assert {c.note for c in claim_checks.with_window_notes(split)} == {"holds on the after start-up only"}


def test_the_report_shows_fig13_on_both_windows_with_numbers(results, tmp_path):
    from kappa.sim.report import write_report

    text = write_report([results("fig13")], tmp_path).read_text()
    rows = {line.split(" | ")[0].strip("| "): line for line in text.splitlines()
            if line.startswith(("| hardware", "| exact sensors", "| no disturbance"))}
    assert set(rows) == {"hardware", "exact sensors", "no disturbance"}
    assert "| 0.00808 | 0.00857 | ESO law | 0.00504 | 0.00246 | backstepping |" in rows["hardware"]
    assert "| 0.00812 | 0.00888 | ESO law | 0.00508 | 0.00173 | backstepping |" in rows["exact sensors"]
    assert "| 0.00808 | 0.00856 | ESO law | 0.00504 | 0.00245 | backstepping |" in rows["no disturbance"]
    assert "after start-up, t >= 2 s [rad]" in text
    assert text.count("(scored on: after start-up, t >= 2 s; holds on the whole run only)") == 3
    assert "| ESO law | kappa | encoder (ESO velocity) |" in text and "| backstepping | backstepping | encoder + gyro |" in text
