"""Who may talk to the dashboard: the token, the Origin and the Host of every request.

The dashboard can arm a motor, so a page on another site must not be able to make the browser
do it (a form posted to http://127.0.0.1:8000/api/arm, a WebSocket opened from a script, a
DNS name rebound to 127.0.0.1). Three checks, each cheap and each enough against one attack:

- the token: a random `secrets.token_urlsafe` made at start, printed in the URL only. Every
  request but the static files (uPlot, the page's script and style) carries it, as the
  X-Kappa-Token header (fetch) or the token query parameter (the page itself, the WebSocket);
  compared in constant time. Another site cannot read it: the page sends no CORS headers, and
  the page's own responses say `frame-ancestors 'none'`, so it cannot be framed either.
- the Origin: every state-changing request (each POST, and the WebSocket, whose life signs keep
  the board armed) must come with the Origin the dashboard is served from
  (http://127.0.0.1:PORT, or http://localhost:PORT); a browser always sends it with a POST and a
  WebSocket, and a page cannot forge it. No Origin at all is refused too.
- the Host: only the address the server listens on, or a loopback name for a loopback address,
  so a rebound DNS name (Host: evil.example) gets nothing, token or not.

Written by hand: Starlette has TrustedHostMiddleware for the Host but nothing for an Origin
that must match exactly or a token in a query string; the three together are a few lines.
"""

from __future__ import annotations

import ipaddress
import secrets
from dataclasses import dataclass, field

TOKEN_HEADER = "x-kappa-token"
LOOPBACK_NAMES = ("127.0.0.1", "localhost", "[::1]")


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


@dataclass
class Guard:
    """The checks for a server on `host`:`port` (see the module doc)."""

    host: str
    port: int
    token: str = field(default_factory=lambda: secrets.token_urlsafe(24))

    @property
    def hosts(self) -> set[str]:
        """Host header values accepted (host:port)."""
        names = {self.host if ":" not in self.host else f"[{self.host}]"}
        if is_loopback(self.host):
            names |= set(LOOPBACK_NAMES)
        return {f"{n}:{self.port}" for n in names}

    @property
    def origins(self) -> set[str]:
        return {f"http://{h}" for h in self.hosts}

    @property
    def url(self) -> str:
        """What the user opens (the only place the token is shown)."""
        host = self.host if ":" not in self.host else f"[{self.host}]"
        return f"http://{host}:{self.port}/?token={self.token}"

    def token_ok(self, token: str | None) -> bool:
        return bool(token) and secrets.compare_digest(token.encode(), self.token.encode())

    def host_refusal(self, headers) -> str | None:
        host = headers.get("host")
        if host not in self.hosts:
            return f"Host {host!r} is not this dashboard's ({', '.join(sorted(self.hosts))})"
        return None

    def read_refusal(self, headers, query_token: str | None = None) -> str | None:
        """Why a request that only reads is refused (None: allowed): the Host and the token."""
        return self.host_refusal(headers) or (None if self.token_ok(headers.get(TOKEN_HEADER) or query_token) else
                                              "no valid token: open the URL that kappa dashboard printed")

    def change_refusal(self, headers, query_token: str | None = None) -> str | None:
        """Why a state-changing request is refused (None: allowed): Host, token and Origin."""
        why = self.read_refusal(headers, query_token)
        if why:
            return why
        origin = headers.get("origin")
        if origin is None:
            return "no Origin header: a state-changing request must come from the dashboard's own page"
        if origin not in self.origins:
            return f"Origin {origin!r} is not the dashboard's own ({', '.join(sorted(self.origins))})"
        return None

    def content_security_policy(self, host_header: str) -> str:
        return (f"default-src 'self'; connect-src 'self' ws://{host_header}; img-src 'self' data:;"
                " style-src 'self' 'unsafe-inline'; frame-ancestors 'none'; base-uri 'none'; form-action 'none'")
