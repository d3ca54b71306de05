"""`kappa dashboard`: a live web page for one board, served from this package, offline.

Parts, each with one job:

- session.py: the one thread that owns the Board (requests, frames, the relayed heartbeat,
  the watch for faults, reboots, missed periods, lost frames, duty saturation);
- recorder.py: record and stop, through the capture's own writer and watch;
- guard.py: the token, the Origin and the Host of every request;
- server.py: the routes and the WebSocket (Starlette on uvicorn); app.py puts them together;
- static/: the page (plain HTML, CSS and JavaScript) and uPlot, vendored;
- foxglove_bridge.py: `--foxglove`, the same rows over the Foxglove WebSocket protocol;
- browser.py: headless Chromium (Debian's, through chromedriver) for the tests and the benchmark;
- bench.py: `kappa bench`'s dashboard.set_to_visible_ms.

Why these parts. The page needs a handful of JSON requests, one WebSocket and static files, and
the safety rules need a hand on every request (the token, the Origin, the WebSocket's life
signs as the heartbeat). Starlette (with uvicorn and the `websockets` library, all maintained
and small) gives exactly routes, a WebSocket and static files, and leaves those checks to us in
a few lines; FastAPI would add pydantic and an OpenAPI schema the page does not use, and Bokeh,
Panel or NiceGUI bring their own server-side widget model and session protocol, where each
button press and the page's liveness are the framework's, not ours to tie to the board's
heartbeat and to check for Origin. Plotting is uPlot 1.6.32 (MIT, from npm, vendored in
static/vendor/uplot with its licence): a 50 kB canvas time-series plotter made for streaming
data, which redraws thousands of points many times a second where SVG-based libraries fall
behind; it needs no build step, so the page is plain files served by the installed package
and no CDN is involved.
"""
