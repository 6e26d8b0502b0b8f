/* anchorcov viewer: draws the tracks of one page (anchorcov/viewer/data.py says what they hold).
 *
 * Hand-written, no dependencies: canvas 2D, and each Voronoi cell clipped from its square by
 * the bisectors' half-planes. Nothing of the paper's metrics is recomputed here: H(t), H*(t)
 * and r(t) (eqs. (2), (17)) come from the results. The frame at state t shows the true
 * positions of state t and the step taken from it: each robot's (r_i, θ_i) and workspace
 * centre of that step (the results' row t + 1; the last state keeps the last step's), the graph
 * of state t and what each robot knew at that step (its gossip of positions, max_age steps).
 * window.anchorcovView exposes what was drawn, for tests.
 */
"use strict";
(function () {
  const PALETTE = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b",
    "#e377c2", "#7f7f7f", "#bcbd22", "#17becf"];
  const TRAIL = 200; // states of trail behind each robot
  const HOVER_PX = 12;
  const FPS_WINDOW = 120; // frames the frame timer averages over
  const data = JSON.parse(document.getElementById("anchorcov-data").textContent);
  const $ = (id) => document.getElementById(id);
  if (data.format !== 1) {
    $("notes").textContent = "This page's data is of format " + data.format + ", which this viewer cannot read.";
    return;
  }

  // -- tracks ------------------------------------------------------------------------------------

  const SCALARS = ["step", "time", "cost", "optimal", "regret", "anchor_x", "anchor_y", "rounds"];
  const ROBOT = ["x", "y", "radius", "angle", "heading", "centre_x", "centre_y", "heard_age"];

  /** One run: its set-up (data.py: run_setup) and per-state columns, scalars (states,) and
   * per-robot (states × n, row-major). */
  class Track {
    constructor(setup) {
      this.setup = setup;
      this.n = setup.n;
      this.cols = {};
      this.count = 0;
      this.capacity = 0;
      this.ageRows = [];
      this.graphCache = null;
    }
    has(name) { return Object.prototype.hasOwnProperty.call(this.cols, name); }
    robot(name, t, i) { return this.cols[name][t * this.n + i]; }
    /** Append one live row (data.py: live_row); arrays grow by doubling. */
    append(row) {
      if (this.count === this.capacity) {
        const cap = Math.max(64, this.capacity * 2);
        for (const name of SCALARS) this.grow(name, cap, 1);
        for (const name of ROBOT) if (name in row) this.grow(name, cap, this.n);
        this.capacity = cap;
      }
      const t = this.count;
      for (const name of SCALARS) this.cols[name][t] = row[name];
      for (const name of ROBOT) {
        if (!(name in row)) continue;
        if (!this.has(name)) this.grow(name, this.capacity, this.n);
        const values = row[name];
        for (let i = 0; i < this.n; i++) this.cols[name][t * this.n + i] = values[i] === null ? NaN : values[i];
      }
      this.count += 1;
    }
    grow(name, cap, width) {
      // A column that starts late (the live centres, from the first step on) reads NaN, not
      // 0, for the states before it: centreAt falls back to the anchor there.
      const next = new Float64Array(cap * width).fill(NaN);
      if (this.has(name)) next.set(this.cols[name]);
      this.cols[name] = next;
    }
  }

  async function gunzip(b64) {
    const text = atob(b64);
    const bytes = new Uint8Array(text.length);
    for (let i = 0; i < text.length; i++) bytes[i] = text.charCodeAt(i);
    const stream = new Blob([bytes]).stream().pipeThrough(new DecompressionStream("gzip"));
    return new Response(stream).arrayBuffer();
  }

  /** A static track: its columns decoded from the blob (float64, little-endian). */
  async function decodeTrack(setup) {
    const track = new Track(setup);
    const values = new Float64Array(await gunzip(setup.blob));
    for (const [name, [offset, rows, width]] of Object.entries(setup.layout)) {
      track.cols[name] = values.subarray(offset, offset + rows * width);
    }
    track.count = setup.states;
    track.capacity = setup.states;
    return track;
  }

  // -- geometry ----------------------------------------------------------------------------------

  /** The square of half-width r about c rotated by θ: geometry.regions.square_geometry's corners
   * (−r,−r), (r,−r), (r,r), (−r,r) rotated, in that (counter-clockwise) order. */
  function square(cx, cy, r, theta) {
    const c = Math.cos(theta), s = Math.sin(theta);
    return [[-r, -r], [r, -r], [r, r], [-r, r]].map(([x, y]) => [c * x - s * y + cx, s * x + c * y + cy]);
  }

  /** Sutherland–Hodgman: the part of a convex polygon where a·p ≤ b. */
  function clip(poly, ax, ay, b) {
    const out = [];
    const n = poly.length;
    for (let k = 0; k < n; k++) {
      const p = poly[k], q = poly[(k + 1) % n];
      const fp = ax * p[0] + ay * p[1] - b, fq = ax * q[0] + ay * q[1] - b;
      if (fp <= 0) out.push(p);
      if ((fp < 0 && fq > 0) || (fp > 0 && fq < 0)) {
        const u = fp / (fp - fq);
        out.push([p[0] + u * (q[0] - p[0]), p[1] + u * (q[1] - p[1])]);
      }
    }
    return out;
  }

  /** The Voronoi cell of points[i] within the convex region: the region clipped by the half-plane
   * ‖q − p_i‖ ≤ ‖q − p_j‖ of every other point. */
  function cell(points, i, region) {
    let poly = region;
    const [xi, yi] = points[i];
    for (let j = 0; j < points.length && poly.length; j++) {
      if (j === i) continue;
      const [xj, yj] = points[j];
      const ax = xj - xi, ay = yj - yi;
      if (ax === 0 && ay === 0) continue;
      poly = clip(poly, ax, ay, 0.5 * (xj * xj + yj * yj - xi * xi - yi * yi));
    }
    return poly;
  }

  /** The graph of state t as neighbour lists (sim.network.neighbours: ids ascending, never i). */
  function graphAt(track, t) {
    const s = track.setup, n = track.n;
    const fixed = s.graph !== "disk";
    if (fixed && track.graphCache) return track.graphCache;
    const out = Array.from({ length: n }, () => []);
    if (s.graph === "complete") {
      for (let i = 0; i < n; i++) for (let j = 0; j < n; j++) if (j !== i) out[i].push(j);
    } else if (s.graph === "ring" || s.graph === "line") {
      const link = (i, j) => { out[i].push(j); out[j].push(i); };
      for (let i = 0; i + 1 < n; i++) link(i, i + 1);
      if (s.graph === "ring" && n > 2) link(n - 1, 0);
      for (const row of out) row.sort((a, b) => a - b);
    } else {
      const reach2 = s.range * s.range;
      for (let i = 0; i < n; i++) {
        for (let j = i + 1; j < n; j++) {
          const dx = track.robot("x", t, j) - track.robot("x", t, i);
          const dy = track.robot("y", t, j) - track.robot("y", t, i);
          if (dx * dx + dy * dy <= reach2) { out[i].push(j); out[j].push(i); }
        }
      }
    }
    if (fixed) track.graphCache = out;
    return out;
  }

  /** How many steps old robot i's freshest position of robot j is at step t, for every (i, j):
   * agent.gossip.gossip_ages, one step at a time from nothing known (max_age + 1). */
  function agesAt(track, t) {
    const n = track.n, cap = track.setup.max_age + 1;
    // On a complete graph every robot hears every other at every step: every age is 0.
    if (track.setup.graph === "complete") return (track.zeroAges ||= new Uint16Array(n * n));
    while (track.ageRows.length <= t) {
      const k = track.ageRows.length;
      const prev = k ? track.ageRows[k - 1] : new Uint16Array(n * n).fill(cap);
      const nb = graphAt(track, k);
      const out = new Uint16Array(n * n);
      for (let i = 0; i < n; i++) {
        for (let j = 0; j < n; j++) {
          let d = prev[i * n + j];
          for (const m of nb[i]) d = Math.min(d, prev[m * n + j]);
          out[i * n + j] = Math.min(d + 1, cap);
        }
        for (const m of nb[i]) out[i * n + m] = 0;
        out[i * n + i] = 0;
      }
      track.ageRows.push(out);
    }
    return track.ageRows[t];
  }

  /** The results' row that describes step s (the step taken from state s): s + 1, or the last. */
  const stepRow = (track, s) => Math.min(s + 1, track.count - 1);

  /** Robot i's (r_i, θ_i) at step s. */
  function boundaryAt(track, s, i) {
    const row = stepRow(track, s);
    return [track.robot("radius", row, i), track.robot("angle", row, i)];
  }

  /** The world-frame centre of robot i's workspace at step s: recorded, else the true anchor. */
  function centreAt(track, s, i) {
    if (track.has("centre_x") && track.has("centre_y")) {
      const row = stepRow(track, s);
      const c = [track.robot("centre_x", row, i), track.robot("centre_y", row, i)];
      if (Number.isFinite(c[0]) && Number.isFinite(c[1])) return c;
    }
    return [track.cols.anchor_x[s], track.cols.anchor_y[s]];
  }

  /** What robot i believed at step t, drawn in its common-heading-reference axes with its anchor
   * estimate at that estimate's world position (agent.partition: ⁱp_j = ⁱp_AP + R(δ_i)ᵀ o_j):
   * itself at its position, and every robot j it knew (gossip age a ≤ max_age) at
   * c_i + (p_j − c_j) of step t − a, the offset o_j robot j sent then; its square
   * (c_i, max(r_i, radius_min), θ_i); its Voronoi cell in that square. */
  function ownView(track, t, i) {
    const n = track.n, s = track.setup;
    const ages = agesAt(track, t);
    const [cx, cy] = centreAt(track, t, i);
    const believed = [];
    for (let j = 0; j < n; j++) {
      const age = ages[i * n + j];
      if (j === i) {
        believed.push({ id: j, x: track.robot("x", t, i), y: track.robot("y", t, i), age: 0 });
      } else if (age <= s.max_age) {
        const at = t - age;
        const [jx, jy] = centreAt(track, at, j);
        believed.push({ id: j, x: cx + track.robot("x", at, j) - jx, y: cy + track.robot("y", at, j) - jy, age });
      }
    }
    const [r, theta] = boundaryAt(track, t, i);
    const half = Math.max(r, s.radius_min);
    const sq = square(cx, cy, half, theta);
    const own = believed.findIndex((b) => b.id === i);
    const poly = cell(believed.map((b) => [b.x, b.y]), own, sq);
    return { robot: i, centre: [cx, cy], radius: r, angle: theta, half, square: sq, believed,
      heard: graphAt(track, t)[i].slice(), cell: poly };
  }

  // -- drawing -----------------------------------------------------------------------------------

  /** A canvas with its backing store at the device's pixel ratio, and a world → pixel map. */
  function surface(canvas) {
    const ratio = window.devicePixelRatio || 1;
    const w = canvas.clientWidth, h = canvas.clientHeight;
    if (canvas.width !== Math.round(w * ratio) || canvas.height !== Math.round(h * ratio)) {
      canvas.width = Math.round(w * ratio);
      canvas.height = Math.round(h * ratio);
    }
    const ctx = canvas.getContext("2d");
    ctx.setTransform(1, 0, 0, 1, 0, 0);
    ctx.clearRect(0, 0, canvas.width, canvas.height);
    return { ctx, ratio, width: canvas.width, height: canvas.height };
  }

  function mapper(sf, extent) {
    const [x0, x1, y0, y1] = extent;
    const pad = 8 * sf.ratio;
    const scale = Math.min((sf.width - 2 * pad) / (x1 - x0), (sf.height - 2 * pad) / (y1 - y0));
    const ox = (sf.width - scale * (x1 - x0)) / 2, oy = (sf.height - scale * (y1 - y0)) / 2;
    const f = (x, y) => [ox + (x - x0) * scale, oy + (y1 - y) * scale];
    f.scale = scale;
    f.inverse = (px, py) => [x0 + (px - ox) / scale, y1 - (py - oy) / scale];
    return f;
  }

  function pathOf(ctx, map, poly) {
    ctx.beginPath();
    poly.forEach(([x, y], k) => { const [px, py] = map(x, y); if (k) ctx.lineTo(px, py); else ctx.moveTo(px, py); });
    ctx.closePath();
  }

  function star(ctx, px, py, r) {
    ctx.beginPath();
    for (let k = 0; k < 10; k++) {
      const a = -Math.PI / 2 + (k * Math.PI) / 5, rr = k % 2 ? r * 0.45 : r;
      ctx.lineTo(px + rr * Math.cos(a), py + rr * Math.sin(a));
    }
    ctx.closePath();
  }

  const colour = (i) => PALETTE[i % PALETTE.length];

  function densityImage(track) {
    const d = track.setup.density;
    if (!d || d.kind === "uniform") return null;
    if (!track.densityCanvases) {
      const raw = atob(d.frames), k = d.cells;
      track.densityCanvases = d.times.map((_, f) => {
        const off = document.createElement("canvas");
        off.width = k; off.height = k;
        const img = off.getContext("2d").createImageData(k, k);
        for (let row = 0; row < k; row++) {
          for (let col = 0; col < k; col++) {
            const v = raw.charCodeAt(f * k * k + row * k + col);
            const at = ((k - 1 - row) * k + col) * 4; // raster row 0 is y-min: the image's bottom
            img.data[at] = 255; img.data[at + 1] = 140; img.data[at + 2] = 0; img.data[at + 3] = Math.round(v * 0.55);
          }
        }
        off.getContext("2d").putImageData(img, 0, 0);
        return off;
      });
    }
    const time = track.cols.time[view.step];
    let best = 0;
    d.times.forEach((ft, f) => { if (Math.abs(ft - time) < Math.abs(d.times[best] - time)) best = f; });
    return track.densityCanvases[best];
  }

  /** The density raster scaled onto a canvas of the world view's size once, so that a frame
   * copies it pixel for pixel instead of resampling it (the costliest part of a frame). */
  function densityLayer(track, sf, map) {
    const image = densityImage(track);
    if (!image) return null;
    const key = `${track.densityCanvases.indexOf(image)}/${sf.width}/${sf.height}`;
    if (!track.densityLayer || track.densityLayer.key !== key) {
      const off = document.createElement("canvas");
      off.width = sf.width; off.height = sf.height;
      const [x0, x1, y0, y1] = track.setup.extent;
      const [px0, py1] = map(x0, y1), [px1, py0] = map(x1, y0);
      const ctx = off.getContext("2d");
      ctx.imageSmoothingEnabled = true;
      ctx.drawImage(image, px0, py1, px1 - px0, py0 - py1);
      track.densityLayer = { key, canvas: off };
    }
    return track.densityLayer.canvas;
  }

  function drawWorld(track, t) {
    const sf = surface($("world"));
    const { ctx, ratio } = sf;
    const s = track.setup, n = track.n;
    const map = mapper(sf, s.extent);
    const show = (id) => $(id).checked;
    const positions = [];
    for (let i = 0; i < n; i++) positions.push([track.robot("x", t, i), track.robot("y", t, i)]);
    const anchor = [track.cols.anchor_x[t], track.cols.anchor_y[t]];
    const nominal = square(anchor[0], anchor[1], s.workspace.radius, s.workspace.angle);
    const layer = show("show-density") ? densityLayer(track, sf, map) : null;
    if (layer) ctx.drawImage(layer, 0, 0);
    const cells = positions.map((_, i) => cell(positions, i, nominal));
    if (show("show-cells")) {
      cells.forEach((poly, i) => {
        if (poly.length < 3) return;
        pathOf(ctx, map, poly);
        ctx.fillStyle = colour(i) + "22"; ctx.fill();
        ctx.strokeStyle = "#555"; ctx.lineWidth = ratio; ctx.stroke();
      });
    }
    pathOf(ctx, map, nominal);
    ctx.strokeStyle = "#000"; ctx.lineWidth = 2 * ratio; ctx.stroke();
    const squares = [];
    for (let i = 0; i < n; i++) {
      const [r, theta] = boundaryAt(track, t, i);
      const [cx, cy] = centreAt(track, t, i);
      const half = Math.max(r, s.radius_min);
      squares.push({ centre: [cx, cy], radius: r, angle: theta, vertices: square(cx, cy, half, theta) });
    }
    if (show("show-squares")) {
      ctx.setLineDash([4 * ratio, 3 * ratio]);
      squares.forEach((q, i) => {
        pathOf(ctx, map, q.vertices);
        ctx.strokeStyle = colour(i) + (i === view.robot ? "ff" : "88");
        ctx.lineWidth = (i === view.robot ? 2 : 1) * ratio; ctx.stroke();
      });
      ctx.setLineDash([]);
    }
    const graph = graphAt(track, t);
    const edges = [];
    graph.forEach((row, i) => row.forEach((j) => { if (j > i) edges.push([i, j]); }));
    if (show("show-edges")) {
      // Opaque: a path of many crossing translucent lines is slow to rasterise.
      ctx.strokeStyle = "#c4c4c4"; ctx.lineWidth = ratio;
      ctx.beginPath();
      for (const [i, j] of edges) {
        const [ax, ay] = map(...positions[i]), [bx, by] = map(...positions[j]);
        ctx.moveTo(ax, ay); ctx.lineTo(bx, by);
      }
      ctx.stroke();
    }
    if (show("show-trails")) {
      const from = Math.max(0, t - TRAIL);
      for (let i = 0; i < n; i++) {
        ctx.beginPath();
        for (let k = from; k <= t; k++) {
          const [px, py] = map(track.robot("x", k, i), track.robot("y", k, i));
          if (k === from) ctx.moveTo(px, py); else ctx.lineTo(px, py);
        }
        ctx.strokeStyle = colour(i) + "aa"; ctx.lineWidth = 1.5 * ratio; ctx.stroke();
      }
    }
    // The anchor estimates the robots centred their squares on, then the true anchor.
    if (track.has("centre_x")) {
      squares.forEach((q, i) => {
        const [px, py] = map(...q.centre);
        ctx.strokeStyle = colour(i); ctx.lineWidth = 1.5 * ratio;
        ctx.beginPath(); ctx.moveTo(px - 3 * ratio, py - 3 * ratio); ctx.lineTo(px + 3 * ratio, py + 3 * ratio);
        ctx.moveTo(px - 3 * ratio, py + 3 * ratio); ctx.lineTo(px + 3 * ratio, py - 3 * ratio); ctx.stroke();
      });
    }
    const [ax, ay] = map(...anchor);
    star(ctx, ax, ay, 8 * ratio);
    ctx.fillStyle = "#000"; ctx.fill();
    const pixels = positions.map(([x, y]) => map(x, y));
    const body = 5 * ratio;
    pixels.forEach(([px, py], i) => {
      if (track.has("heading")) {
        const h = track.robot("heading", t, i);
        ctx.beginPath(); ctx.moveTo(px, py);
        ctx.lineTo(px + 2.6 * body * Math.cos(h), py - 2.6 * body * Math.sin(h));
        ctx.strokeStyle = "#222"; ctx.lineWidth = 1.5 * ratio; ctx.stroke();
      }
    });
    pixels.forEach(([px, py], i) => {
      ctx.beginPath(); ctx.arc(px, py, body, 0, 2 * Math.PI);
      ctx.fillStyle = colour(i); ctx.fill();
      ctx.strokeStyle = i === view.robot ? "#000" : "#fff"; ctx.lineWidth = (i === view.robot ? 2 : 1) * ratio; ctx.stroke();
    });
    if (n <= 60) {
      ctx.font = `${11 * ratio}px sans-serif`; ctx.fillStyle = "#111";
      pixels.forEach(([px, py], i) => ctx.fillText(String(i), px + body + 2 * ratio, py - body));
    }
    return { positions, pixels, anchor, nominal, cells, squares, edges, map };
  }

  function drawOwn(track, t) {
    const sf = surface($("own"));
    const { ctx, ratio } = sf;
    const i = view.robot;
    const own = ownView(track, t, i);
    let reach = 1.2 * Math.SQRT2 * own.half;
    for (const b of own.believed) reach = Math.max(reach, 1.1 * Math.hypot(b.x - own.centre[0], b.y - own.centre[1]));
    const [cx, cy] = own.centre;
    const map = mapper(sf, [cx - reach, cx + reach, cy - reach, cy + reach]);
    if (own.cell.length >= 3) {
      pathOf(ctx, map, own.cell);
      ctx.fillStyle = colour(i) + "40"; ctx.fill();
      ctx.strokeStyle = colour(i); ctx.lineWidth = 1.5 * ratio; ctx.stroke();
    }
    pathOf(ctx, map, own.square);
    ctx.strokeStyle = colour(i); ctx.lineWidth = 2 * ratio; ctx.setLineDash([6 * ratio, 4 * ratio]); ctx.stroke();
    ctx.setLineDash([]);
    const me = own.believed.find((b) => b.id === i);
    const [mx, my] = map(me.x, me.y);
    ctx.strokeStyle = "#888"; ctx.lineWidth = ratio;
    for (const j of own.heard) {
      const b = own.believed.find((q) => q.id === j);
      if (!b) continue;
      const [px, py] = map(b.x, b.y);
      ctx.beginPath(); ctx.moveTo(mx, my); ctx.lineTo(px, py); ctx.stroke();
    }
    const [sx, sy] = map(cx, cy);
    star(ctx, sx, sy, 7 * ratio);
    ctx.fillStyle = "#000"; ctx.fill();
    const body = 5 * ratio;
    ctx.font = `${11 * ratio}px sans-serif`;
    const pixels = [];
    for (const b of own.believed) {
      const [px, py] = map(b.x, b.y);
      pixels.push([px, py]);
      ctx.beginPath(); ctx.arc(px, py, b.id === i ? body * 1.4 : body, 0, 2 * Math.PI);
      if (b.age === 0) { ctx.fillStyle = colour(b.id); ctx.fill(); ctx.strokeStyle = "#000"; }
      else { ctx.fillStyle = "#fff"; ctx.fill(); ctx.strokeStyle = colour(b.id); }
      ctx.lineWidth = 1.5 * ratio; ctx.stroke();
      ctx.fillStyle = "#111";
      ctx.fillText(b.age ? `${b.id} (${b.age} steps old)` : String(b.id), px + body + 2 * ratio, py - body);
    }
    own.pixels = pixels;
    own.map = map;
    return own;
  }

  /** The curves without their cursor, drawn once per track, size and scale (and again as a
   * live track grows), into an offscreen canvas: a frame then only copies it. */
  function curvesImage(track, width, height, ratio) {
    const logRegret = $("log-regret").checked;
    const key = `${track.count}/${width}/${height}/${logRegret}`;
    if (track.curves && track.curves.key === key) return track.curves;
    const off = document.createElement("canvas");
    off.width = width; off.height = height;
    const ctx = off.getContext("2d");
    const times = track.cols.time.subarray(0, track.count);
    const s = track.setup;
    const tEnd = Math.max(times[track.count - 1] || 0, (s.steps || 0) * s.dt, s.dt);
    const panels = [
      { title: "H(t) and H*(t)", series: [["cost", "#1f77b4", "H(t)"], ["optimal", "#000", "H*(t)"]], log: false },
      { title: logRegret ? "r(t) = H(t) − H*(t), log scale" : "r(t) = H(t) − H*(t)", series: [["regret", "#d62728", "r(t)"]], log: logRegret, zero: !logRegret },
    ];
    const gap = 16 * ratio, left = 56 * ratio, top = 18 * ratio, bottom = 26 * ratio;
    const pw = (width - left * 2 - gap) / 2, ph = height - top - bottom;
    panels.forEach((panel, k) => {
      const x0 = left + k * (pw + gap + left);
      const fx = (time) => x0 + (time / tEnd) * pw;
      let lo = Infinity, hi = -Infinity;
      for (const [name] of panel.series) {
        const v = track.cols[name];
        for (let q = 0; q < track.count; q++) {
          const y = v[q];
          if (!Number.isFinite(y) || (panel.log && y <= 0)) continue;
          lo = Math.min(lo, y); hi = Math.max(hi, y);
        }
      }
      if (!Number.isFinite(lo)) { lo = panel.log ? 1e-12 : 0; hi = 1; }
      if (panel.zero) lo = Math.min(lo, 0);
      if (!panel.log && hi > lo) { const m = 0.04 * (hi - lo); hi += m; if (!panel.zero || lo < 0) lo -= m; }
      const tr = panel.log ? (y) => Math.log10(Math.max(y, lo)) : (y) => y;
      const a = tr(lo), b = tr(hi) === a ? a + 1 : tr(hi);
      const fy = (y) => top + ph - ((tr(y) - a) / (b - a)) * ph;
      ctx.strokeStyle = "#ccc"; ctx.lineWidth = ratio; ctx.strokeRect(x0, top, pw, ph);
      ctx.fillStyle = "#222"; ctx.font = `${11 * ratio}px sans-serif`;
      ctx.fillText(panel.title, x0, top - 5 * ratio);
      const label = (y) => (panel.log ? y.toExponential(0) : Math.abs(y) >= 100 || (Math.abs(y) < 0.01 && y !== 0) ? y.toExponential(1) : y.toFixed(2));
      ctx.fillText(label(hi), x0 - left + 4 * ratio, top + 10 * ratio);
      ctx.fillText(label(lo), x0 - left + 4 * ratio, top + ph);
      ctx.fillText("0 s", x0, top + ph + 14 * ratio);
      ctx.fillText(`${tEnd.toFixed(1)} s`, x0 + pw - 30 * ratio, top + ph + 14 * ratio);
      panel.series.forEach(([name, col, legend], row) => {
        const v = track.cols[name];
        ctx.beginPath();
        let started = false;
        for (let q = 0; q < track.count; q++) {
          if (!Number.isFinite(v[q]) || (panel.log && v[q] <= 0)) { started = false; continue; }
          const px = fx(times[q]), py = fy(v[q]);
          if (started) ctx.lineTo(px, py); else { ctx.moveTo(px, py); started = true; }
        }
        ctx.strokeStyle = col; ctx.lineWidth = 1.5 * ratio;
        if (name === "optimal") ctx.setLineDash([5 * ratio, 4 * ratio]);
        ctx.stroke(); ctx.setLineDash([]);
        ctx.fillStyle = col;
        ctx.fillText(legend, x0 + pw - 46 * ratio, top + 14 * ratio * (1 + row));
      });
      panel.x0 = x0; panel.width = pw; panel.top = top; panel.height = ph; panel.fx = fx;
    });
    track.curves = { key, image: off, panels, tEnd };
    return track.curves;
  }

  function drawCurves(track, t) {
    const sf = surface($("curves"));
    const { ctx, ratio, width, height } = sf;
    const curves = curvesImage(track, width, height, ratio);
    ctx.drawImage(curves.image, 0, 0);
    ctx.strokeStyle = "#000"; ctx.lineWidth = ratio;
    ctx.beginPath();
    for (const p of curves.panels) {
      const cx = p.fx(track.cols.time[t]);
      ctx.moveTo(cx, p.top); ctx.lineTo(cx, p.top + p.height);
    }
    ctx.stroke();
    return curves;
  }

  // -- the page's state --------------------------------------------------------------------------

  const view = {
    mode: data.mode, tracks: new Map(), track: null, key: null, step: 0, robot: 0,
    playing: false, speed: 1, follow: true, frames: [], drawn: null, mouse: null,
    connection: data.mode === "live" ? "connecting" : null, received: [], summary: null,
  };
  const keyOf = (point, method, seed) => `${point}/${method}/${seed}`;
  const setups = new Map(data.tracks.map((s) => [keyOf(s.point, s.method, s.seed), s]));

  async function trackFor(key) {
    if (!view.tracks.has(key)) {
      const setup = setups.get(key);
      view.tracks.set(key, view.mode === "live" ? new Track(setup) : await decodeTrack(setup));
    }
    return view.tracks.get(key);
  }

  function fillSelect(id, values, labels, chosen) {
    const el = $(id);
    el.innerHTML = "";
    values.forEach((v, k) => {
      const opt = document.createElement("option");
      opt.value = String(v); opt.textContent = labels ? labels[k] : String(v);
      el.appendChild(opt);
    });
    if (values.map(String).includes(String(chosen))) el.value = String(chosen);
    return values.find((v) => String(v) === el.value);
  }

  /** Make (point, method, seed, robot) the shown track, falling back to what exists. */
  async function select(sel) {
    const cur = view.key || {};
    const want = { ...cur, ...sel };
    const points = [...new Set(data.tracks.map((s) => s.point))];
    const point = fillSelect("point", points, points.map((p) => (data.points.find((q) => q.index === p) || {}).label || `point ${p}`), want.point ?? points[0]);
    const methods = data.methods.filter((m) => data.tracks.some((s) => s.point === point && s.method === m));
    const method = fillSelect("method", methods, methods.map((m) => (data.styles[m] || {}).label || m), want.method ?? methods[0]);
    const seeds = data.tracks.filter((s) => s.point === point && s.method === method).map((s) => s.seed).sort((a, b) => a - b);
    const seed = fillSelect("seed", seeds, null, want.seed ?? seeds[0]);
    const key = keyOf(point, method, seed);
    const track = await trackFor(key);
    view.key = { point, method, seed };
    view.track = track;
    const robots = [...Array(track.n).keys()];
    view.robot = fillSelect("robot", robots, robots.map((i) => `robot ${i}`), sel.robot ?? view.robot ?? 0) ?? 0;
    $("slider").max = String(Math.max(0, track.count - 1));
    view.step = Math.min(view.step, Math.max(0, track.count - 1));
    showNotes();
    draw();
    return state();
  }

  function setStep(k) {
    const track = view.track;
    if (!track || !track.count) return state();
    view.step = Math.max(0, Math.min(track.count - 1, Math.round(k)));
    if (view.mode === "live") view.follow = view.step === track.count - 1;
    draw();
    return state();
  }

  function draw() {
    const track = view.track;
    if (!track || !track.count) { $("step-label").textContent = view.connection === "connecting" ? "waiting for the run's first state" : "no state yet"; return; }
    const t = view.step;
    const world = drawWorld(track, t);
    const own = drawOwn(track, t);
    const curves = drawCurves(track, t);
    const [r, theta] = boundaryAt(track, t, view.robot);
    $("slider").max = String(track.count - 1);
    $("slider").value = String(t);
    $("step-label").textContent = `state ${t} of ${track.count - 1}` + (view.mode === "live" ? ` (${track.setup.steps} steps planned)` : "") + ` · t = ${track.cols.time[t].toFixed(2)} s · H = ${fmt(track.cols.cost[t])} · r = ${fmt(track.cols.regret[t])}`;
    $("own-title").textContent = `Robot ${view.robot}'s own view at step ${t}: r = ${r.toFixed(3)} m, θ = ${(theta * 180 / Math.PI).toFixed(1)}°, knows ${own.believed.length - 1} of ${track.n - 1} robots, hears ${own.heard.length}`;
    view.drawn = { world, own, curves, step: t };
    const now = performance.now();
    view.frames.push(now);
    if (view.frames.length > FPS_WINDOW) view.frames.shift();
    hover();
  }

  const fmt = (v) => (Number.isFinite(v) ? (Math.abs(v) >= 1000 || (Math.abs(v) < 1e-3 && v !== 0) ? v.toExponential(3) : v.toFixed(4)) : "—");

  function showNotes() {
    const track = view.track;
    const notes = [...(track ? track.setup.notes : [])];
    if (track && !track.has("centre_x") && (view.mode === "live" || track.setup.centres === "anchor")) {
      notes.unshift(view.mode === "live"
        ? "No workspace centres yet (each robot reports its own with its first command): every robot's square is drawn about the true anchor, and its own view places the others at their true anchor-relative positions."
        : "These results record no workspace centres (written before the centre_x/centre_y columns): every robot's square is drawn about the true anchor, and its own view places the others at their true anchor-relative positions.");
    }
    if (track && !track.has("heading")) notes.push("These results record no headings: robots are drawn without them.");
    $("notes").innerHTML = "";
    for (const text of notes) { const li = document.createElement("li"); li.textContent = text; $("notes").appendChild(li); }
    view.notes = notes;
  }

  function fps() {
    const f = view.frames;
    if (f.length < 2) return 0;
    return ((f.length - 1) * 1000) / (f[f.length - 1] - f[0]);
  }

  function state() {
    const d = view.drawn, track = view.track;
    const out = {
      mode: view.mode, scenario: data.scenario, playing: view.playing, connection: view.connection,
      notes: view.notes || [], fps: fps(), received: view.received.slice(), summary: view.summary,
      selection: view.key ? { ...view.key, robot: view.robot } : null,
      states: track ? track.count : 0, centres: track ? (track.has("centre_x") ? "recorded" : "anchor") : null,
    };
    if (!d) return out;
    const poly = (p) => p.map(([x, y]) => [x, y]);
    out.step = d.step;
    out.time = track.cols.time[d.step];
    out.cost = track.cols.cost[d.step];
    out.regret = track.cols.regret[d.step];
    out.positions = poly(d.world.positions);
    out.pixels = poly(d.world.pixels);
    out.anchor = d.world.anchor.slice();
    out.nominal = poly(d.world.nominal);
    out.cells = d.world.cells.map(poly);
    out.squares = d.world.squares.map((q) => ({ centre: q.centre.slice(), radius: q.radius, angle: q.angle, vertices: poly(q.vertices) }));
    out.edges = d.world.edges.map((e) => e.slice());
    out.own = {
      robot: d.own.robot, centre: d.own.centre.slice(), radius: d.own.radius, angle: d.own.angle,
      square: poly(d.own.square), cell: poly(d.own.cell), heard: d.own.heard.slice(),
      believed: d.own.believed.map((b) => ({ ...b })), pixels: poly(d.own.pixels),
    };
    return out;
  }

  // -- hover -------------------------------------------------------------------------------------

  function hover() {
    const tip = $("tooltip");
    const d = view.drawn, m = view.mouse;
    if (!d || !m) { tip.hidden = true; return; }
    const track = view.track, t = d.step;
    let best = -1, bestD = HOVER_PX * (window.devicePixelRatio || 1);
    const pixels = m.canvas === "world" ? d.world.pixels : d.own.pixels;
    pixels.forEach(([px, py], k) => { const dd = Math.hypot(px - m.px, py - m.py); if (dd <= bestD) { best = k; bestD = dd; } });
    if (best < 0) { tip.hidden = true; return; }
    const i = m.canvas === "world" ? best : d.own.believed[best].id;
    const [r, theta] = boundaryAt(track, t, i);
    const lines = [];
    if (m.canvas === "world") {
      lines.push(`robot ${i}`, `position (${track.robot("x", t, i).toFixed(3)}, ${track.robot("y", t, i).toFixed(3)}) m (truth)`);
    } else {
      const b = d.own.believed[best];
      lines.push(`robot ${i}, as robot ${d.own.robot} believes it`, `at (${b.x.toFixed(3)}, ${b.y.toFixed(3)}) m, ${b.age ? `${b.age} steps old` : "this step"}`);
    }
    lines.push(`agreed (r, θ) = (${r.toFixed(4)} m, ${(theta * 180 / Math.PI).toFixed(2)}°) at step ${t}`);
    if (track.has("heading")) lines.push(`heading ${(track.robot("heading", t, i) * 180 / Math.PI).toFixed(1)}°`);
    if (track.has("heard_age")) {
      const age = track.robot("heard_age", t, i);
      lines.push(Number.isFinite(age) ? `last message heard by the world ${age.toFixed(2)} s before this state` : "last message: none heard yet");
    } else {
      lines.push("last message's age: not recorded in results files");
    }
    tip.textContent = lines.join("\n");
    tip.hidden = false;
    tip.style.left = `${m.clientX + 14}px`;
    tip.style.top = `${m.clientY + 14}px`;
    view.hovered = { canvas: m.canvas, robot: i, text: tip.textContent };
  }

  function onMove(ev, canvasId) {
    const ratio = window.devicePixelRatio || 1;
    view.mouse = { canvas: canvasId, px: ev.offsetX * ratio, py: ev.offsetY * ratio, clientX: ev.pageX, clientY: ev.pageY };
    hover();
  }

  // -- playing -----------------------------------------------------------------------------------

  function tick() {
    if (!view.playing) return;
    const track = view.track;
    if (view.step >= track.count - 1) {
      if (view.mode === "live" && view.connection === "open") { requestAnimationFrame(tick); return; }
      pause();
      return;
    }
    view.step = Math.min(track.count - 1, view.step + view.speed);
    draw();
    requestAnimationFrame(tick);
  }

  function play() {
    if (view.playing || !view.track) return;
    if (view.step >= view.track.count - 1 && view.mode !== "live") view.step = 0;
    view.playing = true; view.frames = [];
    $("play").textContent = "❚❚ pause";
    requestAnimationFrame(tick);
  }

  function pause() {
    view.playing = false;
    $("play").textContent = "▶ play";
  }

  // -- live --------------------------------------------------------------------------------------

  function connect() {
    const token = new URLSearchParams(location.search).get("token");
    const url = `${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws${token ? `?token=${encodeURIComponent(token)}` : ""}`;
    const socket = new WebSocket(url);
    const status = (text) => { view.connection = text; $("connection").textContent = { connecting: "connecting…", open: "live", ended: "run ended", closed: "connection closed" }[text] || text; };
    status("connecting");
    socket.onopen = () => status("open");
    socket.onmessage = (ev) => {
      const msg = JSON.parse(ev.data);
      const track = view.track;
      if (msg.type === "states") {
        const first = track.count === 0;
        for (const row of msg.rows) track.append(row);
        if (first) showNotes();
        view.received.push({ at: performance.now(), steps: msg.rows.map((r) => r.step) });
        if (view.follow) view.step = track.count - 1;
        if (!view.playing) draw();
      } else if (msg.type === "end") {
        view.summary = msg.summary;
        status("ended");
      }
    };
    socket.onclose = () => { if (view.connection !== "ended") status("closed"); };
    socket.onerror = () => status("closed");
  }

  // -- wiring ------------------------------------------------------------------------------------

  $("title").textContent = `${data.scenario}: ${data.mode === "live" ? "live run" : data.source}`;
  $("play").addEventListener("click", () => (view.playing ? pause() : play()));
  $("slider").addEventListener("input", (ev) => { pause(); setStep(Number(ev.target.value)); });
  $("speed").addEventListener("change", (ev) => { view.speed = Number(ev.target.value); });
  for (const id of ["point", "method", "seed"]) $(id).addEventListener("change", () => select({ [id]: id === "method" ? $(id).value : Number($(id).value) }));
  $("robot").addEventListener("change", () => { view.robot = Number($("robot").value); draw(); });
  for (const id of ["show-density", "show-cells", "show-squares", "show-edges", "show-trails", "log-regret"]) $(id).addEventListener("change", draw);
  $("world").addEventListener("mousemove", (ev) => onMove(ev, "world"));
  $("own").addEventListener("mousemove", (ev) => onMove(ev, "own"));
  for (const id of ["world", "own"]) $(id).addEventListener("mouseleave", () => { view.mouse = null; hover(); });
  $("world").addEventListener("click", () => { if (view.hovered && view.hovered.canvas === "world") { view.robot = view.hovered.robot; $("robot").value = String(view.robot); draw(); } });
  $("curves").addEventListener("click", (ev) => {
    const c = view.drawn && view.drawn.curves;
    if (!c) return;
    const rect = ev.target.getBoundingClientRect(), px = (ev.clientX - rect.left) * (window.devicePixelRatio || 1);
    for (const p of c.panels) {
      if (px >= p.x0 && px <= p.x0 + p.width) {
        const time = ((px - p.x0) / p.width) * c.tEnd;
        const times = view.track.cols.time;
        let k = 0;
        while (k + 1 < view.track.count && times[k + 1] <= time) k++;
        pause(); setStep(k);
      }
    }
  });
  document.addEventListener("keydown", (ev) => {
    if (ev.target.tagName === "SELECT" || (ev.target.tagName === "INPUT" && ev.target.type !== "range")) return;
    if (ev.key === " ") { ev.preventDefault(); view.playing ? pause() : play(); }
    else if (ev.key === "ArrowRight") { pause(); setStep(view.step + 1); }
    else if (ev.key === "ArrowLeft") { pause(); setStep(view.step - 1); }
  });
  window.addEventListener("resize", draw);
  if (data.mode === "live") $("connection").hidden = false;

  const ready = select({}).then((s) => { if (data.mode === "live") connect(); return s; });
  window.anchorcovView = {
    ready, state, setStep, select, play, pause, fps,
    frames: () => view.frames.slice(),
    setSpeed: (k) => { view.speed = k; $("speed").value = String(k); },
  };
})();
