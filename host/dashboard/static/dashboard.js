/* kappa dashboard: the page. Plain JavaScript and uPlot (vendored, served by the dashboard).
 *
 * One WebSocket brings the board's rows, events and status about 30 times a second; the page
 * answers every update with a life sign ({"type": "alive"}), which the server relays to the
 * board as its heartbeat: when this page closes, hangs or loses the connection, the board
 * disarms itself within its heartbeat timeout. Requests that change anything are POSTs with
 * the token of the URL (the server also checks their Origin).
 *
 * window.kappa exposes what the tests read: stats (updates, draws, the board time drawn),
 * setLatencies (ms from a control's change to the applied value on the page), the plot data.
 */
"use strict";

(function () {
  const WINDOW_S = 10;                       // board seconds shown
  const token = new URLSearchParams(location.search).get("token") || "";
  const $ = (id) => document.getElementById(id);
  const kappa = window.kappa = {
    stats: { updates: 0, rowsReceived: 0, draws: 0, freshDraws: 0, lastDrawnT: null, lifeSigns: 0, connected: false },
    setLatencies: [], params: {}, status: null, info: null, plots: {}, data: null,
  };

  // ------------------------------------------------------------------ requests
  async function post(path, payload) {
    let response;
    try {
      response = await fetch(path, {
        method: "POST", headers: { "Content-Type": "application/json", "X-Kappa-Token": token },
        body: JSON.stringify(payload || {}), cache: "no-store",
      });
    } catch (err) {
      return { ok: false, reason: "the dashboard did not answer: " + err };
    }
    try {
      return await response.json();
    } catch (err) {
      return { ok: false, reason: "HTTP " + response.status };
    }
  }

  function commandResult(result) {
    $("command-reason").textContent = result.ok ? "" : result.reason;
    return result;
  }

  // ------------------------------------------------------------------ formatting
  function fmt(x, digits) {
    if (x === null || x === undefined || Number.isNaN(x)) return "-";
    if (typeof x !== "number") return String(x);
    if (Number.isInteger(x)) return String(x);
    return String(Number(x.toPrecision(digits || 6)));
  }
  function pct(x) { return x === null || x === undefined ? "-" : (100 * x).toFixed(1) + " %"; }

  // ------------------------------------------------------------------ plots
  const SERIES = {
    angle: { title: "angle and reference [rad]", series: [["y", "y (measured)", "#1f77b4"], ["r", "r (reference)", "#222"], ["xh1", "xh1 (ESO)", "#9467bd"]] },
    error: { title: "tracking error y - r [rad]", series: [["e", "y - r", "#d62728"]] },
    torque: { title: "torque [N m]", series: [["u_unc", "requested (eq. 12)", "#ff7f0e"], ["u", "applied (eq. 21)", "#1f77b4"],
      ["u_delivered", "delivered (motor model)", "#2ca02c"], ["limit_hi", "+limit", "#999"], ["limit_lo", "-limit", "#999"]] },
    kappa: { title: "reduction factor kappa (eq. 22)", series: [["kappa", "kappa", "#8c564b"]] },
    velocity: { title: "velocity [rad/s]", series: [["xh2", "xh2 (ESO)", "#17becf"], ["gyro", "gyro", "#bcbd22"]] },
    perturbation: { title: "ESO perturbation xh3 [rad/s^2]", series: [["xh3", "xh3 (ESO)", "#e377c2"]] },
  };
  const columns = ["t"];
  for (const p of Object.values(SERIES)) for (const s of p.series) if (!columns.includes(s[0])) columns.push(s[0]);
  const data = kappa.data = Object.fromEntries(columns.map((c) => [c, []]));

  function makePlots() {
    const width = Math.max(300, $("plots").clientWidth - 4);
    for (const [key, p] of Object.entries(SERIES)) {
      const opts = {
        title: p.title, width: width, height: 150, legend: { live: false },
        scales: { x: { time: false } }, cursor: { show: false },
        axes: [{ label: "board time [s]", size: 32 }, { size: 60 }],
        series: [{ label: "t [s]" }, ...p.series.map((s) => ({ label: s[1], stroke: s[2], width: 1,
          dash: s[0].startsWith("limit") ? [6, 4] : undefined, points: { show: false } }))],
        hooks: {},
      };
      kappa.plots[key] = new uPlot(opts, [[], ...p.series.map(() => [])], $("plot-" + key));
    }
    // a plot scrolled out of view is not redrawn (it is brought up to date when it comes back)
    const seen = new IntersectionObserver((entries) => {
      for (const e of entries) {
        const key = e.target.id.replace("plot-", "");
        visible[key] = e.isIntersecting;
        if (e.isIntersecting) drawPlot(key);
      }
    });
    for (const key of Object.keys(SERIES)) { visible[key] = true; seen.observe($("plot-" + key)); }
  }
  const visible = {};
  function drawPlot(key) {
    const p = SERIES[key];
    kappa.plots[key].setData([data.t, ...p.series.map((s) => data[s[0]])]);
  }

  function addRows(rows) {
    const limit = kappa.params.torque_limit ? kappa.params.torque_limit.value : null;
    for (const r of rows) {
      if (data.t.length && r.t < data.t[data.t.length - 1]) for (const c of columns) data[c].length = 0;   // a reboot
      for (const c of columns) {
        if (c === "limit_hi") data[c].push(limit);
        else if (c === "limit_lo") data[c].push(limit === null ? null : -limit);
        else data[c].push(r[c] === undefined ? null : r[c]);
      }
    }
    kappa.stats.rowsReceived += rows.length;
    const t = data.t;
    if (!t.length) return;
    let cut = 0;
    while (cut < t.length && t[cut] < t[t.length - 1] - WINDOW_S) cut++;
    if (cut) for (const c of columns) data[c].splice(0, cut);
  }

  // Drawn once per animation frame at most, however many updates came meanwhile: a slow
  // renderer draws less often but still answers every update at once (its life signs).
  let drawPending = false;
  function draw() {
    if (drawPending || !kappa.plots.angle) return;
    drawPending = true;
    requestAnimationFrame(() => {
      drawPending = false;
      for (const key of Object.keys(SERIES)) if (visible[key]) drawPlot(key);
      const st = kappa.stats, t = data.t;
      st.draws++;
      if (t.length) {
        const last = t[t.length - 1];
        if (st.lastDrawnT === null || last !== st.lastDrawnT) st.freshDraws++;
        st.lastDrawnT = last;
      }
    });
  }

  // ------------------------------------------------------------------ parameters
  function paramPanel(p) {
    if (p.name.startsWith("reference_")) return $("params-reference");
    return p.group === "controller" ? $("params-controller") : $("params-board");
  }

  function buildParam(p) {
    const div = document.createElement("div");
    div.className = "param";
    div.id = "param-" + p.name;
    div.title = p.doc || "";
    const unit = p.unit ? ` <span class="unit">[${p.unit}]</span>` : "";
    const step = p.kind === "int" ? 1 : Math.pow(10, Math.floor(Math.log10((p.max - p.min) / 1000)));
    let inputs;
    if (p.options) {
      inputs = `<select id="input-${p.name}">` + p.options.map((o) => `<option value="${o[0]}">${o[0]}: ${o[1]}</option>`).join("") + "</select>";
    } else {
      inputs = `<input type="range" id="slider-${p.name}" min="${p.min}" max="${p.max}" step="${step}">` +
               `<input type="number" id="input-${p.name}" step="any">`;
    }
    div.innerHTML = `<label for="input-${p.name}">${p.name}${unit}</label><div class="inputs">${inputs}</div>` +
      `<span class="applied" id="applied-${p.name}"></span> <small>[${fmt(p.min)}, ${fmt(p.max)}] ${p.unit || ""},` +
      ` default ${fmt(p.default)}</small><div class="reason" id="reason-${p.name}"></div>`;
    paramPanel(p).appendChild(div);
    const input = div.querySelector("#input-" + p.name);
    const slider = div.querySelector("#slider-" + p.name);
    if (slider) {
      slider.addEventListener("input", () => { input.value = slider.value; });
      slider.addEventListener("change", () => sendParam(p.name, Number(slider.value)));
    }
    input.addEventListener("change", () => {
      const text = input.value.trim();
      if (text === "") { showParam(p.name); return; }
      sendParam(p.name, Number(text));
    });
  }

  function showParam(name) {
    const p = kappa.params[name];
    const input = $("input-" + name), slider = $("slider-" + name);
    if (!p || !input) return;
    if (document.activeElement !== input) input.value = fmt(p.value);
    if (slider) slider.value = p.value;
    $("applied-" + name).textContent = "applied: " + fmt(p.value) + (p.unit ? " " + p.unit : "");
    if (name === "reference_mode") $("streamed").hidden = p.value !== 3;
  }

  async function sendParam(name, value) {
    const t0 = performance.now();
    const div = $("param-" + name);
    div.classList.add("pending");
    const result = await post("/api/param", { name: name, value: value });
    const answered = performance.now();
    div.classList.remove("pending");
    const p = kappa.params[name];
    if (result.ok) {
      p.value = result.applied;
      $("reason-" + name).textContent = "";
    } else {
      if (result.kept !== null && result.kept !== undefined) p.value = result.kept;
      $("reason-" + name).textContent = result.reason;
    }
    $("input-" + name).blur();
    showParam(name);
    requestAnimationFrame(() => {
      kappa.setLatencies.push({ name: name, value: value, ok: !!result.ok, ms: performance.now() - t0,
                                answerMs: answered - t0, applied: result.ok ? result.applied : result.kept });
    });
  }

  function setParams(params, rebuild) {
    for (const p of params) {
      const known = kappa.params[p.name];
      kappa.params[p.name] = p;
      if (!known || rebuild) { if (!$("param-" + p.name)) buildParam(p); }
      showParam(p.name);
    }
  }

  function setupStreamed(info) {
    const range = (info.ranges && info.ranges.position) || { min: -3.14, max: 3.14 };
    const slider = $("streamed-r-range"), input = $("streamed-r");
    slider.min = range.min; slider.max = range.max; slider.step = (range.max - range.min) / 1000; slider.value = 0;
    input.value = 0;
    const send = async (r) => { commandResult(await post("/api/reference", { r: r })); };
    slider.addEventListener("input", () => { input.value = slider.value; });
    slider.addEventListener("change", () => send(Number(slider.value)));
    input.addEventListener("change", () => { slider.value = input.value; send(Number(input.value)); });
  }

  // ------------------------------------------------------------------ status, info, banners, events
  const dismissed = {};
  function banner(id, level, text, count) {
    let el = $("banner-" + id);
    if (!text || (dismissed[id] !== undefined && dismissed[id] >= count)) { if (el) el.remove(); return; }
    if (!el) {
      el = document.createElement("div");
      el.id = "banner-" + id;
      el.innerHTML = "<span></span><button type='button' title='dismiss'>x</button>";
      el.querySelector("button").addEventListener("click", () => { dismissed[id] = Number(el.dataset.count); el.remove(); });
      $("banners").appendChild(el);
    }
    if (el.className !== level) el.className = level;
    el.dataset.count = count;
    setText(el.querySelector("span"), text);
  }

  // DOM writes only where something changed: a page redrawn 30 times a second stays cheap
  function setText(el, text) { if (el.textContent !== text) el.textContent = text; }
  function setDisabled(el, value) { if (el.disabled !== value) el.disabled = value; }

  function showStatus(s) {
    kappa.status = s;
    const armed = $("armed-state");
    setText(armed, s.armed ? "ARMED" : "disarmed");
    const cls = "state" + (s.armed ? " armed" : "");
    if (armed.className !== cls) armed.className = cls;
    setDisabled($("arm"), s.armed || !!s.link_error);
    setDisabled($("disarm"), !!s.link_error);
    const rec = s.recording;
    setDisabled($("rec-start"), !!rec || !!s.link_error);
    setDisabled($("rec-stop"), !rec);
    setText($("rec-status"), rec ? `recording ${rec.name}: ${rec.frames} frames, ${Math.round(rec.seconds)} s` : (kappa.savedText || ""));
    banner("link", "error", s.link_error ? "the link to the board failed: " + s.link_error : "", 1);
    const faults = s.faults.map((f) => f.name + " (" + f.doc + ")").join("; ");
    banner("fault", "error", faults ? "fault: " + faults + ". The board disarmed itself; Disarm clears it." : "", s.faults.length);
    const reboots = s.reboots.length;
    banner("reboot", "error", reboots ? `the board rebooted ${reboots} time${reboots > 1 ? "s" : ""} (last: ${s.reboots[reboots - 1].why}): ` +
      "it is disarmed and runs the parameters saved in its EEPROM" : "", reboots);
    banner("overrun", "warning", s.overruns ? `the board missed ${s.overruns} control period${s.overruns > 1 ? "s" : ""}: ` +
      "a period's work outlasted Ts" : "", s.overruns || 0);
    banner("duty", "warning", s.duty_saturated ? `duty saturation in ${s.duty_saturated} frames (now ${fmt(s.duty, 3)}): ` +
      "the H-bridge cannot give the torque asked at this speed (the board's motor model)" : "", s.duty_saturated);
    const dropped = s.counters && s.counters.tx_dropped ? s.counters.tx_dropped : 0;
    const lost = [s.lost_frames ? `${s.lost_frames} frames lost on the link in ${s.gaps} gaps` : "",
                  dropped ? `the board dropped ${dropped} frames since boot (its transmit buffer was full)` : ""].filter(Boolean);
    banner("lost", "warning", lost.join("; "), s.lost_frames + dropped);
    const now = performance.now();
    if (!showStatus.infoAt || now - showStatus.infoAt > 500) { showStatus.infoAt = now; showInfo(); }
  }

  function showInfo() {
    const i = kappa.info, s = kappa.status;
    if (!i || !s) return;
    const load = s.load || {};
    const rows = [
      ["spec", `${i.spec_name} (${i.spec_hash})`], ["firmware", i.firmware_version],
      ["controller", `${i.options}, kappa-codegen ${i.generator_version}`], ["numeric", i.numeric],
      ["port", i.port], ["EEPROM at boot", i.eeprom], ["reset cause", (i.reset_cause || []).join(", ") || "-"],
      ["state", s.state_names.join(" ") || "-"], ["board time", s.t_ms === null ? "-" : (s.t_ms / 1000).toFixed(2) + " s"],
      ["telemetry", s.telemetry_rate_hz ? s.telemetry_rate_hz.toFixed(1) + " Hz (board time)" : "-"],
      ["control step", load.step_cycles === null || load.step_cycles === undefined ? "-" :
        `${load.step_cycles} cycles of ${fmt(load.period_cycles)} (${pct(load.step_load)}), max ${load.step_cycles_max}`],
      ["control period (max)", load.period_cycles_max === null || load.period_cycles_max === undefined ? "-" :
        (load.period_cycles_max === 65535 ? "a period outlasted Ts (overrun)" : `${load.period_cycles_max} cycles (${pct(load.period_load_max)}) since boot`)],
      ["lost frames", `${s.lost_frames} in ${s.gaps} gaps`], ["requests resent", s.retries],
      ["pages open", s.pages], ["heartbeats relayed", s.heartbeats_relayed],
    ];
    if (s.counters) for (const [k, v] of Object.entries(s.counters)) rows.push(["COUNTERS " + k, fmt(v)]);
    const table = $("info");
    rows.forEach(([k, v], i) => {
      let tr = table.rows[i];
      if (!tr) { tr = table.insertRow(); tr.insertCell(); tr.insertCell(); }
      setText(tr.cells[0], k);
      setText(tr.cells[1], String(v));
    });
    while (table.rows.length > rows.length) table.deleteRow(-1);
  }

  function addEvents(events) {
    const list = $("events");
    for (const e of events) {
      const li = document.createElement("li");
      li.className = e.kind;
      li.textContent = `${e.t_host_s.toFixed(2)} s ${e.kind}${e.name ? " " + e.name : ""}: ${e.text}`;
      list.prepend(li);
    }
    while (list.children.length > 200) list.lastChild.remove();
  }

  // ------------------------------------------------------------------ the stream
  let socket = null;
  function connect() {
    socket = new WebSocket(`ws://${location.host}/ws?token=${encodeURIComponent(token)}`);
    socket.onmessage = (msg) => {
      const m = JSON.parse(msg.data);
      if (m.type === "hello") {
        kappa.info = m.info;
        $("board-line").textContent = `${m.info.spec_name} · firmware ${m.info.firmware_version} · ${m.info.numeric} · ${m.info.port}`;
        setParams(m.params, true);
        if (!kappa.plots.angle) { makePlots(); setupStreamed(m.info); }
        for (const c of columns) data[c].length = 0;
        addRows(m.rows);
        $("events").replaceChildren();
        addEvents(m.events);
        showStatus(m.status);
        draw();
        kappa.stats.connected = true;
        banner("connection", "error", "", 0);
        return;
      }
      if (m.type !== "update") return;
      socket.send(JSON.stringify({ type: "alive", n: m.n }));      // the life sign: first, before any work
      kappa.stats.lifeSigns++;
      kappa.stats.updates++;
      if (m.params) setParams(m.params, false);
      if (m.rows.length) { addRows(m.rows); draw(); }
      if (m.events.length) addEvents(m.events);
      showStatus(m.status);
    };
    socket.onclose = () => {
      kappa.stats.connected = false;
      banner("connection", "error", "no connection to the dashboard: the board stops getting heartbeats and disarms; reconnecting...", 1);
      setTimeout(connect, 1000);
    };
  }

  $("arm").addEventListener("click", async () => commandResult(await post("/api/arm")));
  $("disarm").addEventListener("click", async () => commandResult(await post("/api/disarm")));
  $("rec-start").addEventListener("click", async () => {
    const result = commandResult(await post("/api/record/start", { format: $("rec-format").value, name: $("rec-name").value.trim() }));
    if (result.ok) $("rec-status").textContent = "recording " + result.name;
  });
  $("rec-stop").addEventListener("click", async () => {
    const result = commandResult(await post("/api/record/stop"));
    if (result.ok) {
      kappa.lastRecording = result;
      $("command-reason").textContent = "";
      kappa.savedText = `saved ${result.file}: ${result.frames} frames, ${result.lost_frames} lost`;
      $("rec-status").textContent = kappa.savedText;
    }
  });
  window.addEventListener("resize", () => {
    const width = Math.max(300, $("plots").clientWidth - 4);
    for (const plot of Object.values(kappa.plots)) plot.setSize({ width: width, height: 150 });
  });
  connect();
})();
