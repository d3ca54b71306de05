"""Closed loop with the fixed-point C (software in the loop) on the paper's fig. 12 scenario.

The fixed-point controller (host.sil.SilController with numeric "fixed": the generated C through its
float API, as the firmware calls it) replaces the Python float64 law; its angle trajectory must
stay within 5 % of the float run's RMS tracking error of the float run's trajectory.
"""

import numpy as np
import pytest

from kappa.host.sil import SilController, sil_backend
from kappa.sim.scenarios import run_scenario

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def runs():
    return run_scenario("fig12"), run_scenario("fig12", kappa_backend=sil_backend("fixed"))


def test_fig12_fixed_tracks_like_float(runs):
    ref, fx = runs
    a, b = ref.run("with ESO").trace, fx.run("with ESO").trace
    assert a.diverged_at_s is None and b.diverged_at_s is None
    rms_diff = float(np.sqrt(np.mean((a.x1 - b.x1) ** 2)))
    rms_err = float(np.sqrt(np.mean(a.error ** 2)))
    print(f"fig12: fixed-point trajectory off the float one by {100 * rms_diff / rms_err:.1f} % of its RMS error")
    assert rms_diff <= 0.05 * rms_err, (rms_diff, rms_err)


def test_fig12_claims_come_out_as_with_the_float_controller(runs):
    ref, fx = runs
    for mine, theirs in zip(fx.claims, ref.claims):
        assert mine.holds == theirs.holds, (mine.to_json(), theirs.to_json())


def test_fixed_sil_controller_has_the_python_controllers_interface(spec):
    c = SilController(spec, {"prediction_time": 0.3}, label="x", numeric="fixed")
    assert c.label == "x" and c.sample_time == spec.tunable("sample_time").default
    assert c.tunables["prediction_time"] == float(np.float32(0.3))   # what the C holds (kappa_param_set)
