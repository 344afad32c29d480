// cyolo live viewer. Lists the sensors of GET /v1/sensors, opens the chosen sensor's
// WebSocket /v1/sensors/{name}/stream?points=N and draws every frame it sends as a
// bird's-eye view: points coloured by height, detections (thin boxes), tracks (thick boxes
// with id, speed, heading arrow and trail) and zones with their counts. With a sensor's
// `background=learn`, objects whose `source` is `cluster` (foreground points no network box
// explains) are drawn dashed, tracks say `cluster` and `static` in their label, and the
// points are coloured by the learned background instead of by height: the first
// `cloud_foreground` points of `cloud` (foreground) bright, the rest (background, or not
// learned yet) dim grey. Plain
// JS and a 2D canvas; nothing is fetched from anywhere but this server.
//
// LiDAR frame: x forward (up on screen), y left (left on screen), z up, metres; yaw counter-
// clockwise from +x. Unknown message fields are ignored; a message whose `version` is not
// VERSION is skipped.
//
// What was drawn is exposed on <body> for tests: data-frames (messages drawn),
// data-boxes (detections + tracks of the last draw), data-clusters (those of them whose
// source is `cluster`, drawn dashed), data-points (points of the last draw
// inside the canvas), data-foreground (foreground points of the last draw inside the
// canvas; absent without `cloud_foreground`), data-regions (view regions drawn dashed: one a view of the sensor's
// cover), data-errors (uncaught errors so far; data-last-error the newest).
"use strict";

(() => {
  const VERSION = 1; // the stream message version this page understands
  const POINTS = 20000; // ?points= asked of the stream
  const TRAIL = 30; // centres kept per track
  const TRAIL_STALE = 20; // frames a vanished track's trail stays
  const POLL_MS = 2000; // /v1/sensors poll
  const FPS_WINDOW_MS = 5000; // measured FPS window
  const BACKOFF_MIN_MS = 500;
  const BACKOFF_MAX_MS = 10000;
  const BACKGROUND = "#101418";
  const CLASS_COLOURS = { Car: "#4fc3f7", Van: "#4dd0e1", Truck: "#81c784", Pedestrian: "#ffb74d", Cyclist: "#f06292" };
  const OTHER_COLOURS = ["#ba68c8", "#e57373", "#aed581", "#fff176", "#90a4ae"];
  const BUCKETS = 16; // height colours: blue (low) to red (high)
  const FOREGROUND_COLOUR = "#ffee58"; // points closer than the learned background
  const BACKGROUND_POINT_COLOUR = "#56606b"; // learned background (and not learned yet)
  const BUCKET_COLOURS = Array.from({ length: BUCKETS }, (_, i) => `hsl(${Math.round(240 - (240 * i) / (BUCKETS - 1))}, 85%, 55%)`);

  const body = document.body;
  const canvas = document.getElementById("bev");
  const ctx = canvas.getContext("2d");
  const select = document.getElementById("sensor");
  const connEl = document.getElementById("conn");
  const statusEl = document.getElementById("status");
  const timingsEl = document.getElementById("timings");
  const zonesEl = document.getElementById("zones");

  // --- errors, for people and for the browser test --------------------------------------
  let errorCount = 0;
  function recordError(message) {
    errorCount += 1;
    body.dataset.errors = String(errorCount);
    body.dataset.lastError = String(message).slice(0, 300);
  }
  window.addEventListener("error", (e) => recordError(e.message || "error"));
  window.addEventListener("unhandledrejection", (e) => recordError((e.reason && e.reason.message) || String(e.reason)));

  // --- small helpers ------------------------------------------------------------------
  const finite = (v) => typeof v === "number" && Number.isFinite(v);
  const num = (v, d = 0) => (finite(v) ? v : d);
  const list = (v) => (Array.isArray(v) ? v : []);
  const dict = (v) => (v && typeof v === "object" && !Array.isArray(v) ? v : {});
  const fmt = (v, digits = 1) => (finite(v) ? v.toFixed(digits) : "–");
  const otherColours = new Map();
  function colour(cls) {
    const name = typeof cls === "string" ? cls : "?";
    if (CLASS_COLOURS[name]) return CLASS_COLOURS[name];
    if (!otherColours.has(name)) {
      otherColours.set(name, OTHER_COLOURS[otherColours.size % OTHER_COLOURS.length]);
    }
    return otherColours.get(name);
  }

  // --- state ------------------------------------------------------------------------------
  const state = {
    sensors: [], // from /v1/sensors
    sensorNote: "",
    wanted: new URLSearchParams(location.search).get("sensor"),
    // With `cyolo serve --api-key-file`: the page's `?key=KEY`, sent with every API call.
    key: new URLSearchParams(location.search).get("key"),
    current: null, // the sensor shown
    socket: null,
    connText: "connecting…",
    backoff: BACKOFF_MIN_MS,
    retry: null,
    frame: null, // the last message drawn
    frames: 0, // messages drawn
    skippedSequences: 0,
    badMessages: 0,
    notice: "",
    arrivals: [], // performance.now() of recent messages
    trails: new Map(), // track_id -> { points: [[x, y]], seen: frames, cls }
    region: null, // the model's BEV region, from /v1/model
    zRange: [-2.0, 1.25],
  };
  const view = { scale: 10, ox: 0, oy: 0, width: 0, height: 0, dpr: 1, moved: false };

  // world (x forward, y left) -> canvas pixels (x up, y left)
  const sx = (y) => view.ox - y * view.scale;
  const sy = (x) => view.oy - x * view.scale;

  // --- view: fit, resize, zoom, pan ---------------------------------------------------------
  // The regions the current sensor's detector covers, one a view of its cover (from
  // /v1/sensors, in the detector frame); the model's region when the list has none.
  function viewRegions() {
    const sensor = state.sensors.find((s) => s.name === state.current);
    const ok = (r) => r && ["x_min", "x_max", "y_min", "y_max"].every((k) => finite(r[k]));
    const views = list(sensor && sensor.views)
      .map((v) => dict(v).region)
      .filter(ok);
    if (views.length) return views;
    return state.region ? [state.region] : [];
  }

  function fit() {
    const regions = viewRegions();
    const r = regions.length
      ? {
          x_min: Math.min(...regions.map((g) => g.x_min)),
          x_max: Math.max(...regions.map((g) => g.x_max)),
          y_min: Math.min(...regions.map((g) => g.y_min)),
          y_max: Math.max(...regions.map((g) => g.y_max)),
        }
      : { x_min: 0, x_max: 40, y_min: -40, y_max: 40 };
    const spanY = r.y_max - r.y_min + 10;
    const spanX = r.x_max - r.x_min + 10;
    view.scale = Math.max(0.5, Math.min(view.width / spanY, view.height / spanX));
    view.ox = view.width / 2 + ((r.y_max + r.y_min) / 2) * view.scale;
    view.oy = view.height / 2 + ((r.x_max + r.x_min) / 2) * view.scale;
  }

  function resize() {
    const rect = canvas.getBoundingClientRect();
    const w = Math.max(1, Math.round(rect.width));
    const h = Math.max(1, Math.round(rect.height));
    const dpr = window.devicePixelRatio || 1;
    if (w === view.width && h === view.height && dpr === view.dpr) return;
    view.ox += (w - view.width) / 2;
    view.oy += (h - view.height) / 2;
    Object.assign(view, { width: w, height: h, dpr });
    canvas.width = Math.round(w * dpr);
    canvas.height = Math.round(h * dpr);
    if (!view.moved) fit();
    draw();
  }

  let redrawPending = false;
  function scheduleRedraw() {
    if (redrawPending) return;
    redrawPending = true;
    requestAnimationFrame(() => {
      redrawPending = false;
      draw();
    });
  }

  // Zoom about the pointer: the world point under it stays put.
  const onWheel = (e) => {
    e.preventDefault();
    const scale = Math.min(400, Math.max(0.5, view.scale * Math.exp(-e.deltaY * 0.0015)));
    const k = scale / view.scale;
    view.ox = e.offsetX - (e.offsetX - view.ox) * k;
    view.oy = e.offsetY - (e.offsetY - view.oy) * k;
    view.scale = scale;
    view.moved = true;
    scheduleRedraw();
  };
  canvas.addEventListener("wheel", onWheel, { passive: false });
  let drag = null;
  canvas.addEventListener("pointerdown", (e) => {
    drag = { x: e.clientX, y: e.clientY };
    canvas.setPointerCapture(e.pointerId);
    canvas.classList.add("dragging");
  });
  canvas.addEventListener("pointermove", (e) => {
    if (!drag) return;
    view.ox += e.clientX - drag.x;
    view.oy += e.clientY - drag.y;
    drag = { x: e.clientX, y: e.clientY };
    view.moved = true;
    scheduleRedraw();
  });
  const endDrag = () => {
    drag = null;
    canvas.classList.remove("dragging");
  };
  canvas.addEventListener("pointerup", endDrag);
  canvas.addEventListener("pointercancel", endDrag);
  canvas.addEventListener("dblclick", () => {
    view.moved = false;
    fit();
    draw();
  });
  window.addEventListener("resize", resize);

  // --- drawing ------------------------------------------------------------------------------
  function path(vertices, close) {
    ctx.beginPath();
    vertices.forEach(([x, y], i) => (i ? ctx.lineTo(sx(y), sy(x)) : ctx.moveTo(sx(y), sy(x))));
    if (close) ctx.closePath();
  }
  function stroke(vertices, close) {
    path(vertices, close);
    ctx.stroke();
  }

  // Text with a dark halo, readable over points and lines.
  function label(text, x, y, style, font) {
    ctx.font = font;
    ctx.lineWidth = 3;
    ctx.strokeStyle = BACKGROUND;
    ctx.strokeText(text, x, y);
    ctx.fillStyle = style;
    ctx.fillText(text, x, y);
  }

  function drawGrid() {
    const step = view.scale > 30 ? 5 : view.scale > 4 ? 10 : 25;
    ctx.lineWidth = 1;
    ctx.strokeStyle = "#222c36";
    ctx.fillStyle = "#4a5866";
    ctx.font = "11px system-ui, sans-serif";
    for (let r = step; r <= 120; r += step) {
      ctx.beginPath();
      ctx.arc(sx(0), sy(0), r * view.scale, 0, 2 * Math.PI);
      ctx.stroke();
      ctx.fillText(`${r} m`, sx(0) + 3, sy(r) - 3);
    }
    ctx.strokeStyle = "#2c3844";
    stroke([[-120, 0], [120, 0]], false);
    stroke([[0, -120], [0, 120]], false);
    // Every view's region, dashed (one for cover=front, ahead and behind for surround).
    const regions = viewRegions();
    ctx.setLineDash([4, 4]);
    ctx.strokeStyle = "#3d4c5c";
    for (const r of regions) {
      stroke([[r.x_min, r.y_min], [r.x_max, r.y_min], [r.x_max, r.y_max], [r.x_min, r.y_max]], true);
    }
    ctx.setLineDash([]);
    document.body.dataset.regions = String(regions.length);
  }

  // Draws the cloud: by height, or with `foreground` (a count) background grey and the
  // first `foreground` points bright. Returns [points drawn, foreground points drawn].
  function drawCloud(cloud, foreground) {
    const n = Math.floor(cloud.length / 3);
    const [z0, z1] = state.zRange;
    const size = view.scale > 25 ? 2.5 : 1.5;
    const labelled = Number.isInteger(foreground) && foreground >= 0;
    const paths = labelled ? [new Path2D(), new Path2D()] : BUCKET_COLOURS.map(() => new Path2D());
    let drawn = 0;
    let fg = 0;
    for (let i = 0; i < n; i++) {
      const [x, y, z] = [cloud[3 * i], cloud[3 * i + 1], cloud[3 * i + 2]];
      if (!finite(x) || !finite(y) || !finite(z)) continue;
      const [px, py] = [sx(y), sy(x)];
      if (px < 0 || py < 0 || px >= view.width || py >= view.height) continue;
      let b;
      if (labelled) {
        b = i < foreground ? 1 : 0;
        fg += b;
      } else {
        b = Math.min(BUCKETS - 1, Math.max(0, Math.floor(((z - z0) / (z1 - z0)) * BUCKETS)));
      }
      // Foreground points a little larger, so they stand out of the background.
      const s = labelled && b === 1 ? size + 1 : size;
      paths[b].rect(px - s / 2, py - s / 2, s, s);
      drawn += 1;
    }
    const colours = labelled ? [BACKGROUND_POINT_COLOUR, FOREGROUND_COLOUR] : BUCKET_COLOURS;
    paths.forEach((p, b) => {
      ctx.fillStyle = colours[b];
      ctx.fill(p);
    });
    return [drawn, labelled ? fg : null];
  }

  function zoneSummary(zone) {
    const parts = [];
    for (const [cls, c] of Object.entries(dict(zone.counts))) {
      parts.push(`${cls} in ${num(dict(c).in)} out ${num(dict(c).out)}`);
    }
    for (const [cls, n] of Object.entries(dict(zone.occupancy))) {
      parts.push(`${cls} inside ${num(n)}`);
    }
    return parts.join(" · ");
  }

  function drawZones(zones) {
    for (const zone of zones) {
      const z = dict(zone);
      const v = list(z.vertices).filter((p) => Array.isArray(p) && finite(p[0]) && finite(p[1]));
      if (v.length < 2) continue;
      const line = z.kind === "line" || v.length < 3;
      path(v, !line);
      if (!line) {
        ctx.fillStyle = "rgba(255, 235, 59, 0.07)";
        ctx.fill();
      }
      ctx.setLineDash(line ? [] : [6, 4]);
      ctx.strokeStyle = "#ffeb3b";
      ctx.lineWidth = 2;
      ctx.stroke();
      ctx.setLineDash([]);
      const text = `${typeof z.name === "string" ? z.name : "zone"} ${zoneSummary(z)}`;
      label(text, sx(v[0][1]) + 4, sy(v[0][0]) - 4, "#ffeb3b", "12px system-ui, sans-serif");
    }
  }

  // A drawable box from a detection or track, or null.
  function boxOf(o) {
    const b = dict(o);
    if (!finite(b.x) || !finite(b.y)) return null;
    return { x: b.x, y: b.y, l: Math.max(0.1, num(b.l, 1)), w: Math.max(0.1, num(b.w, 1)), yaw: num(b.yaw, 0) };
  }

  function strokeBox(b, style, width, dashed) {
    ctx.setLineDash(dashed ? [5, 4] : []);
    const c = Math.cos(b.yaw);
    const s = Math.sin(b.yaw);
    const corners = [[1, 1], [1, -1], [-1, -1], [-1, 1]].map(([i, j]) => {
      const [a, d] = [(i * b.l) / 2, (j * b.w) / 2];
      return [b.x + a * c - d * s, b.y + a * s + d * c];
    });
    ctx.strokeStyle = style;
    ctx.lineWidth = width;
    stroke(corners, true);
    // the front: centre to the middle of the front edge
    stroke([[b.x, b.y], [b.x + (c * b.l) / 2, b.y + (s * b.l) / 2]], false);
    ctx.setLineDash([]);
  }

  // Whether a detection or track came from a cluster of foreground points.
  function isCluster(o) {
    return dict(o).source === "cluster";
  }

  function arrow(x0, y0, x1, y1, style) {
    const [ax, ay, bx, by] = [sx(y0), sy(x0), sx(y1), sy(x1)];
    const angle = Math.atan2(by - ay, bx - ax);
    ctx.strokeStyle = style;
    ctx.lineWidth = 2;
    ctx.beginPath();
    ctx.moveTo(ax, ay);
    ctx.lineTo(bx, by);
    for (const side of [-1, 1]) {
      ctx.moveTo(bx, by);
      ctx.lineTo(bx - 9 * Math.cos(angle + side * 0.45), by - 9 * Math.sin(angle + side * 0.45));
    }
    ctx.stroke();
  }

  function drawTrack(t) {
    const b = boxOf(t);
    if (!b) return false;
    const style = colour(t.class);
    if (t.static === true) ctx.globalAlpha = 0.45;
    strokeBox(b, style, 3, isCluster(t));
    const v = list(t.velocity);
    const [vx, vy] = [num(v[0]), num(v[1])];
    const speed = Math.hypot(vx, vy);
    const heading = speed > 0.3 ? Math.atan2(vy, vx) : b.yaw;
    const len = Math.max(b.l / 2 + 1, speed); // one second ahead
    arrow(b.x, b.y, b.x + len * Math.cos(heading), b.y + len * Math.sin(heading), style);
    const id = t.track_id === undefined ? "?" : t.track_id;
    const lift = (Math.hypot(b.l, b.w) / 2) * view.scale + 6;
    const marks = [isCluster(t) ? " cluster" : "", t.static === true ? " static" : ""].join("");
    const text = `#${id} ${(speed * 3.6).toFixed(0)} km/h${marks}`;
    label(text, sx(b.y) + 6, sy(b.x) - lift, style, "bold 12px system-ui, sans-serif");
    ctx.globalAlpha = 1;
    return true;
  }

  function updateTrails(f) {
    const now = state.frames;
    for (const t of list(f.tracks)) {
      const b = dict(t);
      if (b.track_id === undefined || !finite(b.x) || !finite(b.y)) continue;
      let trail = state.trails.get(b.track_id);
      if (!trail) {
        trail = { points: [] };
        state.trails.set(b.track_id, trail);
      }
      trail.points.push([b.x, b.y]);
      if (trail.points.length > TRAIL) trail.points.shift();
      trail.seen = now;
      trail.cls = b.class;
    }
    for (const e of list(f.ended)) state.trails.delete(dict(e).track_id);
    for (const [id, trail] of state.trails) {
      if (now - trail.seen > TRAIL_STALE) state.trails.delete(id);
    }
  }

  function drawTrails() {
    ctx.lineWidth = 2;
    for (const trail of state.trails.values()) {
      if (trail.points.length < 2) continue;
      ctx.globalAlpha = trail.seen === state.frames ? 0.7 : 0.3;
      ctx.strokeStyle = colour(trail.cls);
      stroke(trail.points, false);
    }
    ctx.globalAlpha = 1;
  }

  // Draws the last message; sets data-boxes and data-points.
  function draw() {
    ctx.setTransform(view.dpr, 0, 0, view.dpr, 0, 0);
    ctx.fillStyle = BACKGROUND;
    ctx.fillRect(0, 0, view.width, view.height);
    drawGrid();
    const f = state.frame;
    let points = 0;
    let boxes = 0;
    let clusters = 0;
    let foreground = null;
    if (f) {
      [points, foreground] = drawCloud(list(f.cloud), f.cloud_foreground);
      drawZones(list(f.zones));
      drawTrails();
      for (const d of list(f.detections)) {
        const b = boxOf(d);
        if (!b) continue;
        strokeBox(b, colour(d.class), 1, isCluster(d));
        boxes += 1;
        if (isCluster(d)) clusters += 1;
      }
      for (const t of list(f.tracks)) {
        if (!drawTrack(dict(t))) continue;
        boxes += 1;
        if (isCluster(t)) clusters += 1;
      }
    }
    body.dataset.boxes = String(boxes);
    body.dataset.clusters = String(clusters);
    body.dataset.points = String(points);
    if (foreground === null) delete body.dataset.foreground;
    else body.dataset.foreground = String(foreground);
  }

  // --- the status panel ------------------------------------------------------------------------
  // An element with text content.
  function el(tag, text, className) {
    const e = document.createElement(tag);
    e.textContent = text;
    if (className) e.className = className;
    return e;
  }

  function measuredFps() {
    const a = state.arrivals;
    if (a.length < 2) return null;
    return ((a.length - 1) * 1000) / (a[a.length - 1] - a[0]);
  }

  function renderPanel() {
    const f = dict(state.frame);
    const sensor = state.sensors.find((s) => s.name === state.current);
    const fps = sensor ? sensor.frames_per_second : undefined;
    const age = finite(f.received_unix_ms) ? `${Math.max(0, Date.now() - f.received_unix_ms)} ms` : "–";
    const entries = [
      ["sensor", state.current ? `${state.current}${sensor && sensor.type ? ` (${sensor.type})` : ""}` : "–"],
      ["sequence", finite(f.sequence) ? String(f.sequence) : "–"],
      ["cover", sensor && typeof sensor.cover === "string" ? sensor.cover : "–"],
      ["sensor FPS", fmt(fps)],
      ["received FPS", fmt(measuredFps())],
      ["frames drawn", String(state.frames)],
      ["frames skipped", String(state.skippedSequences)],
      ["points", finite(f.points) ? `${f.points} (${num(f.points_in_region)} in region)` : "–"],
      ["points drawn", body.dataset.points],
      ["packets / gaps", finite(f.packets) ? `${f.packets} / ${num(f.gaps)}` : "–"],
      ["detections", String(list(f.detections).length)],
      ["tracks", String(list(f.tracks).length)],
      ["frame age", age],
    ];
    const bg = sensor ? dict(sensor.background) : {};
    if (typeof bg.state === "string") {
      const pct = (v) => `${(100 * num(v)).toFixed(1)} %`;
      entries.push(["background", `${bg.state}, ${pct(bg.learned_fraction)} learned, ${num(bg.rotations)} rotations`]);
      entries.push(["foreground", `${pct(bg.foreground_fraction)} of points, ${num(bg.clusters)} clusters`]);
    }
    for (const note of [state.sensorNote, state.notice]) if (note) entries.push(["note", note]);
    if (state.badMessages) entries.push(["bad messages", String(state.badMessages)]);
    statusEl.replaceChildren(...entries.flatMap(([k, v]) => [el("dt", k), el("dd", v)]));
    const timings = Object.entries(dict(f.timings_ms)).filter(([, v]) => finite(v));
    timingsEl.replaceChildren(...timings.map(([k, v]) => {
      const tr = document.createElement("tr");
      tr.append(el("td", k), el("td", v.toFixed(1)));
      return tr;
    }));
    const zones = list(f.zones).map(dict);
    const items = zones.map((z) => `${z.name || "zone"} (${z.kind || "?"}): ${zoneSummary(z) || "no counts"}`);
    zonesEl.replaceChildren(...(items.length ? items.map((t) => el("li", t)) : [el("li", "none", "muted")]));
    connEl.textContent = state.connText;
  }

  // --- the stream -------------------------------------------------------------------------------
  function setConn(text, cls) {
    state.connText = text;
    connEl.textContent = text;
    connEl.className = `conn ${cls}`;
  }

  function onMessage(data) {
    let f = null;
    try {
      f = JSON.parse(data);
    } catch (_) {
      // counted below
    }
    if (!f || typeof f !== "object" || Array.isArray(f)) {
      state.badMessages += 1;
      renderPanel();
      return;
    }
    if (f.version !== VERSION) {
      state.notice = `skipping messages of version ${f.version} (this page reads ${VERSION})`;
      renderPanel();
      return;
    }
    state.notice = "";
    state.backoff = BACKOFF_MIN_MS;
    const now = performance.now();
    state.arrivals.push(now);
    while (state.arrivals.length > 2 && now - state.arrivals[0] > FPS_WINDOW_MS) {
      state.arrivals.shift();
    }
    const last = state.frame;
    if (last && finite(last.sequence) && finite(f.sequence) && f.sequence > last.sequence + 1) {
      state.skippedSequences += f.sequence - last.sequence - 1;
    }
    state.frame = f;
    state.frames += 1;
    updateTrails(f);
    draw();
    body.dataset.frames = String(state.frames);
    renderPanel();
  }

  function disconnect() {
    clearTimeout(state.retry);
    const ws = state.socket;
    state.socket = null;
    if (ws) ws.close();
  }

  function connect(name) {
    disconnect();
    const scheme = location.protocol === "https:" ? "wss:" : "ws:";
    const key = state.key ? `&key=${encodeURIComponent(state.key)}` : "";
    const url = `${scheme}//${location.host}/v1/sensors/${encodeURIComponent(name)}/stream?points=${POINTS}${key}`;
    const ws = new WebSocket(url);
    state.socket = ws;
    setConn("connecting…", "");
    ws.onopen = () => state.socket === ws && setConn("live", "open");
    ws.onmessage = (e) => state.socket === ws && typeof e.data === "string" && onMessage(e.data);
    ws.onclose = (e) => {
      if (state.socket !== ws) return;
      state.socket = null;
      setConn(`closed (${e.code}), retrying in ${(state.backoff / 1000).toFixed(1)} s`, "closed");
      state.retry = setTimeout(() => connect(name), state.backoff);
      state.backoff = Math.min(state.backoff * 2, BACKOFF_MAX_MS);
    };
  }

  function show(name) {
    if (name === state.current) return;
    Object.assign(state, { current: name, frame: null, arrivals: [], skippedSequences: 0, backoff: BACKOFF_MIN_MS });
    state.trails.clear();
    select.value = name;
    const params = new URLSearchParams(location.search);
    params.set("sensor", name);
    history.replaceState(null, "", `?${params}`);
    draw();
    renderPanel();
    connect(name);
  }

  select.addEventListener("change", () => show(select.value));

  // --- sensors and model ------------------------------------------------------------------------
  // GET `path` as JSON: the object, or an Error (network, status, body).
  async function getJson(path) {
    try {
      const headers = state.key ? { "x-api-key": state.key } : {};
      const r = await fetch(path, { cache: "no-store", headers });
      if (!r.ok) return new Error(`HTTP ${r.status}`);
      return dict(await r.json());
    } catch (e) {
      return e instanceof Error ? e : new Error(String(e));
    }
  }

  async function pollSensors() {
    const j = await getJson("/v1/sensors");
    if (j instanceof Error) {
      state.sensorNote = `sensor list unavailable: ${j.message}`;
      renderPanel();
      return;
    }
    state.sensors = list(j.sensors).filter((s) => s && typeof s.name === "string");
    const names = state.sensors.map((s) => s.name);
    if ([...select.options].map((o) => o.value).join("\n") !== names.join("\n")) {
      select.replaceChildren(...names.map((n) => new Option(n, n)));
      if (state.current) select.value = state.current;
    }
    state.sensorNote = names.length ? "" : "no sensors configured (cyolo serve --sensor …)";
    if (state.wanted && names.length && !names.includes(state.wanted)) {
      state.sensorNote = `no sensor named ${JSON.stringify(state.wanted)}`;
    }
    if (!state.current && names.length) show(names.includes(state.wanted) ? state.wanted : names[0]);
    // The sensor's views may have changed the regions drawn (and the extent to fit).
    if (!view.moved) fit();
    draw();
    renderPanel();
  }

  // The model's BEV region (drawn dashed until the sensor list names the views) and z range.
  async function loadModel() {
    const j = await getJson("/v1/model");
    if (j instanceof Error) return; // the view works without it
    const region = dict(dict(dict(j.metadata).bev).region);
    if (!["x_min", "x_max", "y_min", "y_max"].every((k) => finite(region[k]))) return;
    state.region = region;
    if (finite(region.z_min) && finite(region.z_max) && region.z_max > region.z_min) {
      state.zRange = [region.z_min, region.z_max];
    }
    if (!view.moved) fit();
    draw();
  }

  resize();
  renderPanel();
  loadModel();
  pollSensors();
  setInterval(pollSensors, POLL_MS);
})();
