"""`kappa dashboard --foxglove`: the same live rows over the Foxglove WebSocket protocol.

A client written here from the protocol's description (JSON text messages serverInfo and
advertise, a JSON subscribe, binary message data: opcode 1, uint32 subscription id, uint64 log
time in ns, then the payload; foxglove-sdk 0.30 asks for the subprotocol foxglove.sdk.v1, older
servers foxglove.websocket.v1: both are offered) against `kappa dashboard --port sim
--plant --foxglove 0`, the emulated board behind it."""

from __future__ import annotations

import asyncio
import json
import re
import struct
import subprocess
import sys
import time

import pytest

pytestmark = [pytest.mark.avr, pytest.mark.slow, pytest.mark.xdist_group("realtime")]  # see tests/conftest.py
foxglove = pytest.importorskip("foxglove", reason="no foxglove-sdk (pip install 'kappa[foxglove]')")

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
TELEMETRY_S = 0.01          # one frame every 10 ms of board time at the defaults


async def _listen(url: str, count: int, timeout_s: float) -> tuple[dict, list[dict], list[tuple[int, dict]]]:
    import websockets

    async with websockets.connect(url, subprotocols=SUBPROTOCOLS, max_size=None) as ws:
        info = json.loads(await ws.recv())
        channels: list[dict] = []
        while not any(c["topic"] == "/kappa/telemetry" for c in channels):
            m = json.loads(await asyncio.wait_for(ws.recv(), 30))
            if m.get("op") == "advertise":
                channels += m["channels"]
        telemetry = next(c for c in channels if c["topic"] == "/kappa/telemetry")
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": telemetry["id"]}]}))
        rows = []
        deadline = time.monotonic() + timeout_s          # the emulated board may run slower than real time
        while len(rows) < count and time.monotonic() < deadline:
            m = await asyncio.wait_for(ws.recv(), 30)
            if isinstance(m, bytes) and m[0] == 1:
                sub, log_time = struct.unpack_from("<IQ", m, 1)
                assert sub == 7
                rows.append((log_time, json.loads(m[13:])))
        return info, channels, rows


def test_foxglove_streams_every_telemetry_row_read_only(tmp_path):
    proc = subprocess.Popen([sys.executable, "-m", "kappa.host.cli", "dashboard", "--port", "sim", "--plant",
                             "--http", "0", "--foxglove", "0", "--eeprom", str(tmp_path / "e.bin"),
                             "--record-dir", str(tmp_path), "--duration", "300"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        match = re.search(r"Foxglove WebSocket on (ws://127\.0\.0\.1:\d+)", line)
        assert match, line + proc.stderr.read()
        t0 = time.time_ns()
        info, channels, rows = asyncio.run(_listen(match.group(1), 100, 120.0))
    finally:
        proc.terminate()
        out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    assert info["op"] == "serverInfo" and info["capabilities"] == [], info      # read-only: nothing to call or set
    telemetry = next(c for c in channels if c["topic"] == "/kappa/telemetry")
    schema = json.loads(telemetry["schema"])
    assert telemetry["encoding"] == "json" and schema["properties"]["y"]["unit"] == "rad"
    assert schema["properties"]["u"]["unit"] == "N m" and {"/kappa/events"} <= {c["topic"] for c in channels}
    assert len(rows) == 100, len(rows)
    seq = [r["seq"] for _, r in rows]
    t = [r["t"] for _, r in rows]
    # every frame the board sent, in order: consecutive sequence numbers (16 bits), 10 ms of board time apart
    assert all((b - a) % 65536 == 1 for a, b in zip(seq, seq[1:])), seq
    assert all(abs((b - a) - TELEMETRY_S) < 1e-6 for a, b in zip(t, t[1:])), t
    for _, r in rows:
        assert r["e"] == pytest.approx(r["y"] - r["r"], abs=1e-6) and abs(r["u"]) <= 0.98
    log_times = [lt for lt, _ in rows]
    assert log_times == sorted(log_times) and t0 <= log_times[0] <= time.time_ns()      # host epoch ns
