"""The dashboard's parts that need no board or browser: who may talk to it (host.dashboard.guard),
the mode selects read from the parameters' docs, and the delivered torque it plots.

The page, the board and the browser together are tests/host/test_dashboard.py."""

from __future__ import annotations

import types

import pytest

from kappa.codegen.spec import standard_tunables
from kappa.host.dashboard.guard import Guard, is_loopback
from kappa.host.dashboard.session import delivered_torque, mode_options
from kappa.host.pins import PinPlant, motor_params

GUARD = Guard("127.0.0.1", 8123, token="t" * 32)
OWN = {"host": "127.0.0.1:8123", "origin": "http://127.0.0.1:8123", "x-kappa-token": "t" * 32}


@pytest.mark.parametrize("change, why", [
    ({}, None),
    ({"host": "localhost:8123", "origin": "http://localhost:8123"}, None),        # the loopback name
    ({"x-kappa-token": None}, "no valid token"),
    ({"x-kappa-token": "t" * 31 + "u"}, "no valid token"),
    ({"origin": None}, "no Origin header"),
    ({"origin": "http://evil.example"}, "Origin 'http://evil.example' is not the dashboard's own"),
    ({"origin": "http://127.0.0.1:8124"}, "is not the dashboard's own"),           # another local site
    ({"origin": "https://127.0.0.1:8123"}, "is not the dashboard's own"),
    ({"origin": "null"}, "is not the dashboard's own"),                            # a sandboxed frame or a file
    ({"host": "evil.example:8123"}, "Host 'evil.example:8123' is not this dashboard's"),   # a rebound name
    ({"host": "127.0.0.1:80"}, "is not this dashboard's"),
])
def test_a_state_changing_request_needs_host_token_and_origin(change, why):
    headers = {k: v for k, v in {**OWN, **change}.items() if v is not None}
    refusal = GUARD.change_refusal(headers)
    assert (refusal is None) if why is None else (why in refusal), refusal


def test_a_read_needs_the_token_not_the_origin_and_the_url_carries_it():
    assert GUARD.read_refusal({"host": "127.0.0.1:8123"}, query_token="t" * 32) is None
    assert "no valid token" in GUARD.read_refusal({"host": "127.0.0.1:8123"})
    assert GUARD.url == "http://127.0.0.1:8123/?token=" + "t" * 32
    assert len(Guard("127.0.0.1", 1).token) >= 32 and Guard("127.0.0.1", 1).token != Guard("127.0.0.1", 1).token
    # another address: only that one, no loopback names
    other = Guard("192.168.1.20", 8000)
    assert other.origins == {"http://192.168.1.20:8000"}
    assert is_loopback("::1") and is_loopback("localhost") and not is_loopback("192.168.1.20")


def test_a_mode_select_has_every_value_the_doc_names():
    doc = next(t.doc for t in standard_tunables(torque_limit=0.98) if t.name == "reference_mode")
    assert mode_options(doc, 0, 3) == [[0, "step"], [1, "harmonic"], [2, "periodic multi-sine"], [3, "streamed"]]
    assert mode_options(doc, 0, 4) is None                 # a value the doc does not name: a number field
    assert mode_options("telemetry frames every N periods", 1, 50) is None


def test_the_delivered_torque_is_the_emulated_motors_at_the_clamped_duty():
    """Against host.pins' motor (the plant side of the emulated board), written separately."""
    p = motor_params()
    motor = types.SimpleNamespace(params=p)
    saturated = 0
    for u, w in ((0.3, 0.0), (-0.5, 2.0), (0.98, 8.0), (-0.98, 25.0), (0.9, 30.0), (-0.98, -25.0)):
        duty, tau = delivered_torque(u, w, p)
        assert tau == pytest.approx(PinPlant.torque(motor, max(-1.0, min(1.0, duty)), w), abs=1e-12)
        if abs(duty) <= 1.0:
            assert tau == pytest.approx(u, abs=1e-12)      # back-EMF compensated: the torque asked for
        else:                                               # torque grows with duty: clamped, it falls short
            saturated += 1
            assert (tau < u) if duty > 1.0 else (tau > u), (u, w, duty, tau)
    assert saturated == 2                                   # both directions of saturation were tried
