"""`kappa dashboard --foxglove`: the same live rows over the Foxglove WebSocket protocol.

The `foxglove-sdk` package runs the server (its own thread, its own `Context`, so two
dashboards in one process do not share channels). Two JSON channels with JSON schemas carrying
units, as in the capture's MCAP: /kappa/telemetry (every display row: the telemetry fields, the
tracking error, the motor model's delivered torque and duty, the state bits) and /kappa/events
(the session's events). Log times are the host's epoch nanoseconds when the frame arrived.

Read-only: the server advertises no capability (no parameters, services or publishing from the
client), so a Foxglove client can watch but cannot change anything; it needs no token.
"""

from __future__ import annotations

import threading
import time

from kappa.host.dashboard.session import BoardSession

TOPIC = "/kappa/telemetry"
EVENT_TOPIC = "/kappa/events"
EXTRA_FIELDS = {"t": ("s", "board time t_ms / 1000"), "e": ("rad", "tracking error y - r"),
                "u_delivered": ("N m", "torque the H-bridge gives at the ESO's velocity (the board's motor model)"),
                "duty": ("", "H-bridge duty the board's motor model asks for (|duty| > 1: saturated)"),
                "state": ("", "the board's state bits"), "seq": ("", "the board's frame sequence number")}


class FoxgloveBridge:
    def __init__(self, session: BoardSession, host: str, port: int) -> None:
        import foxglove

        self.session = session
        self.context = foxglove.Context()
        fields = session.board.manifest["telemetry"]
        props = {f["name"]: {"type": "number", "unit": f.get("unit", ""), "description": f.get("doc", "")}
                 for f in fields}
        for name, (unit, doc) in EXTRA_FIELDS.items():
            props[name] = {"type": ["number", "null"], "unit": unit, "description": doc}
        schema = foxglove.Schema(name="kappa.Telemetry", encoding="jsonschema",
                                 data=_json({"type": "object", "properties": props}))
        self.channel = foxglove.Channel(TOPIC, schema=schema, message_encoding="json", context=self.context)
        event_schema = foxglove.Schema(name="kappa.Event", encoding="jsonschema", data=_json(
            {"type": "object", "properties": {k: {"type": ["string", "number", "null"]}
                                              for k in ("kind", "name", "value", "text", "t_ms", "t_host_s")}}))
        self.events = foxglove.Channel(EVENT_TOPIC, schema=event_schema, message_encoding="json", context=self.context)
        self.server = foxglove.start_server(name=f"kappa {session.hello.spec_name}", host=host, port=port,
                                            context=self.context)
        self.port = self.server.port
        self._event_cursor = 0
        self._lock = threading.Lock()
        session.listeners.append(self.row)

    def row(self, row: dict) -> None:
        """A display row (called in the board thread): logged, and any new events with it."""
        now = time.time_ns()
        message = {k: (v if v == v else None) for k, v in row.items() if k != "i"}    # NaN -> null
        self.channel.log(message, log_time=now)
        with self._lock:
            self._event_cursor, events = self.session.events.since(self._event_cursor)
        for e in events:
            self.events.log({k: e[k] for k in ("kind", "name", "value", "text", "t_ms", "t_host_s")}, log_time=now)

    def stop(self) -> None:
        if self.row in self.session.listeners:
            self.session.listeners.remove(self.row)
        self.server.stop()


def _json(obj) -> bytes:
    import json

    return json.dumps(obj).encode()
