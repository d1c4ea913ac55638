// rhf-opt report: the slider, the play button, the timeline and the violation list of each panel.
// Reads the page's JSON (#rhf-data); draws with plotly (inlined above). window.rhfReport exposes
// the state for tests: ready, drawnMs (time to the first drawn frame), setFrame, frameAt.
(function () {
  "use strict";
  const DATA = JSON.parse(document.getElementById("rhf-data").textContent);
  const COLORS = DATA.colors;
  const CONFIG = { responsive: true, displaylogo: false };
  const report = { ready: false, drawnMs: null, panels: [], setFrame: setFrame, frameAt: frameAt };
  window.rhfReport = report;

  function bisectRight(values, x, key) {
    let lo = 0, hi = values.length;
    while (lo < hi) {
      const mid = (lo + hi) >> 1;
      if ((key ? values[mid][key] : values[mid]) <= x) lo = mid + 1; else hi = mid;
    }
    return lo;
  }

  function frameAt(p, t) {
    const ts = DATA.panels[p].t;
    const k = Math.min(Math.max(bisectRight(ts, t) - 1, 0), ts.length - 1);
    return k + 1 < ts.length && Math.abs(ts[k + 1] - t) < Math.abs(ts[k] - t) ? k + 1 : k;
  }

  function roles(panel, f) {
    return panel.changes[Math.max(bisectRight(panel.changes, f, "frame") - 1, 0)];
  }

  function columns(points, d) {
    const out = [[], [], []];
    for (const q of points) {
      for (let a = 0; a < d; a++) out[a].push(q === null ? null : q[a]);
    }
    return out;
  }

  // the drones, the leader-to-follower edges of the active topology, the affine shape's outline
  function frameTraces(panel, f, highlight) {
    const pos = panel.positions[f], r = roles(panel, f), n = panel.n, d = panel.d;
    const lead = new Array(n).fill(false);
    r.leaders.forEach((i) => (lead[i] = true));
    const hl = new Set(highlight);
    const color = [], size = [], symbol = [], text = [];
    for (let i = 0; i < n; i++) {
      color.push(hl.has(i) ? COLORS.highlight : lead[i] ? COLORS.leader : COLORS.follower);
      size.push(hl.has(i) ? 16 : lead[i] ? 12 : 8);
      symbol.push(lead[i] ? "diamond" : "circle");
      text.push(`drone ${i}: ${lead[i] ? "leader" : "follower"}, slot ${r.slots[i]}`);
    }
    const edges = [];
    for (let i = 0; i < n; i++) {
      if (lead[i]) continue;
      for (const j of r.leaders) edges.push(pos[j], pos[i], null);
    }
    const bySlot = [];
    r.slots.forEach((s, i) => (bySlot[s] = i));
    const outline = [];
    for (const [a, b] of panel.shape) outline.push(pos[bySlot[a]], pos[bySlot[b]], null);
    return { drones: columns(pos, d), edges: columns(edges, d), outline: columns(outline, d),
             marker: { color: color, size: size, symbol: symbol }, text: text };
  }

  function movingTraces(panel, f) {
    const ft = frameTraces(panel, f, []), threeD = panel.d === 3;
    const base = (name, cols, extra) => Object.assign(
      { type: threeD ? "scatter3d" : "scatter", name: name, x: cols[0], y: cols[1] },
      threeD ? { z: cols[2] } : {}, extra);
    return [
      base("leader-follower edges", ft.edges, { mode: "lines", hoverinfo: "skip",
        line: { color: "rgba(60,60,60,0.35)", width: 1 } }),
      base("affine shape", ft.outline, { mode: "lines", hoverinfo: "skip",
        line: { color: "rgba(120,0,160,0.6)", width: 2, dash: "dash" } }),
      base("drones (leaders: red diamonds)", ft.drones, { mode: "markers", text: ft.text, hoverinfo: "text",
        marker: Object.assign({ line: { width: 0 } }, ft.marker) }),
    ];
  }

  function setFrame(p, f, highlight) {
    const panel = DATA.panels[p], st = report.panels[p];
    f = Math.min(Math.max(f | 0, 0), panel.t.length - 1);
    st.frame = f;
    const ft = frameTraces(panel, f, highlight || []), threeD = panel.d === 3;
    const xyz = (k) => [ft.edges[k], ft.outline[k], ft.drones[k]];
    const update = { x: xyz(0), y: xyz(1),
      "marker.color": [null, null, ft.marker.color], "marker.size": [null, null, ft.marker.size],
      "marker.symbol": [null, null, ft.marker.symbol], text: [null, null, ft.text] };
    if (threeD) update.z = xyz(2);
    Plotly.restyle(st.plot, update, st.moving);
    Plotly.relayout(st.timeline, { "shapes[0].x0": panel.t[f], "shapes[0].x1": panel.t[f] });
    st.slider.value = f;
    st.clock.textContent = `t = ${panel.t[f].toFixed(2)} s`;
    return f;
  }

  function timelineFigure(panel) {
    const tl = panel.timeline, traces = [];
    const bars = (name, y, spans, texts, color) => traces.push({ type: "bar", orientation: "h", name: name,
      y: spans.map(() => y), base: spans.map((s) => s[0]), x: spans.map((s) => Math.max(s[1] - s[0], 1e-3)),
      text: texts, textposition: "inside", insidetextanchor: "middle", hovertext: texts, hoverinfo: "text",
      marker: { color: color, line: { color: "white", width: 1 } }, showlegend: false });
    const palette = ["#9ecae1", "#6baed6", "#c6dbef", "#4292c6"];
    bars("leader sets", "leaders", tl.segments.map((s) => [s.start_s, s.end_s]),
      tl.segments.map((s) => `leaders ${s.leaders.join(",")}`), tl.segments.map((_, i) => palette[i % 4]));
    if (tl.blends.length) {
      bars("blends", "blends", tl.blends, tl.blends.map((b) => `blend ${b[0].toFixed(2)}-${b[1].toFixed(2)} s`),
        "#fdae6b");
    }
    const marks = (name, y, items, symbol, color) => traces.push({ type: "scatter", mode: "markers", name: name,
      x: items.map((e) => e.time_s), y: items.map(() => y), text: items.map((e) => e.text || e.label),
      hoverinfo: "text", customdata: items.map((_, i) => i), showlegend: false,
      marker: { symbol: symbol, size: 11, color: color } });
    marks("switches", "switches", tl.switches_s.map((s) => ({ time_s: s, text: `switch at ${s.toFixed(2)} s` })),
      "line-ns-open", "black");
    marks("events", "events", tl.events, "x", "#8c2d04");
    marks("violations", "violations", tl.violations, "triangle-down", "#d62728");
    const shapes = [{ type: "line", xref: "x", yref: "paper", x0: 0, x1: 0, y0: 0, y1: 1,
      line: { color: "#d62728", width: 2 } }];
    for (const s of tl.switches_s) {
      shapes.push({ type: "line", xref: "x", yref: "paper", x0: s, x1: s, y0: 0, y1: 1,
        line: { color: "rgba(0,0,0,0.3)", width: 1, dash: "dot" } });
    }
    const layout = { height: 200, margin: { l: 80, r: 10, t: 10, b: 35 }, barmode: "overlay", shapes: shapes,
      xaxis: { title: { text: "t (s)" }, range: [0, tl.end_s] },
      yaxis: { type: "category", categoryorder: "array", fixedrange: true,
        categoryarray: ["violations", "events", "switches", "blends", "leaders"] } };
    return [traces, layout];
  }

  // 3D: x and y to scale, height stretched to a quarter of the longer side at least (a flat
  // route stays readable), the legend top left inside the scene, clear of the mode bar; 2D: the
  // legend beside the plot, off the paths
  function plotLayout(panel) {
    const legend = { itemsizing: "constant", font: { size: 10 } };
    if (panel.d === 3) {
      const lo = [Infinity, Infinity, Infinity], hi = [-Infinity, -Infinity, -Infinity];
      for (const frame of panel.positions) {
        for (const q of frame) {
          for (let a = 0; a < 3; a++) { lo[a] = Math.min(lo[a], q[a]); hi[a] = Math.max(hi[a], q[a]); }
        }
      }
      const span = [0, 1, 2].map((a) => Math.max(hi[a] - lo[a], 1e-6)), m = Math.max(...span);
      return { height: 560, margin: { l: 0, r: 0, t: 0, b: 0 }, uirevision: "keep",
        legend: Object.assign({ x: 0, y: 1, bgcolor: "rgba(255,255,255,0.7)" }, legend),
        scene: { aspectmode: "manual", aspectratio: { x: span[0] / m, y: span[1] / m, z: Math.max(span[2] / m, 0.25) },
                 camera: { eye: { x: 0.35, y: -1.35, z: 0.95 } },
                 xaxis: { title: { text: "x (m)" } }, yaxis: { title: { text: "y (m)" } },
                 zaxis: { title: { text: "z (m)" } } } };
    }
    return { height: 560, margin: { l: 50, r: 10, t: 10, b: 40 }, legend: legend, uirevision: "keep",
      xaxis: { title: { text: "x (m)" } }, yaxis: { title: { text: "y (m)" }, scaleanchor: "x", scaleratio: 1 } };
  }

  function select(p, v) {
    const item = DATA.panels[p].timeline.violations[v];
    setFrame(p, frameAt(p, item.time_s), item.agents);
    document.querySelectorAll(`#panel-${p} .violation`).forEach((el) =>
      el.classList.toggle("selected", Number(el.dataset.index) === v));
  }

  function play(p) {
    const st = report.panels[p], panel = DATA.panels[p];
    if (st.timer) { cancelAnimationFrame(st.timer); st.timer = null; st.button.textContent = "play"; return; }
    const step = Math.max(1, Math.round(panel.t.length / 600));  // about 20 s for the whole flight
    st.button.textContent = "pause";
    const tick = () => {
      const next = st.frame + step >= panel.t.length ? 0 : st.frame + step;
      setFrame(p, next);
      st.timer = requestAnimationFrame(tick);
    };
    st.timer = requestAnimationFrame(tick);
  }

  const drawn = DATA.panels.map((panel, p) => {
    const root = document.getElementById(`panel-${p}`);
    const st = { frame: 0, timer: null, plot: root.querySelector(".plot"), timeline: root.querySelector(".timeline"),
      slider: root.querySelector(".slider"), clock: root.querySelector(".clock"), button: root.querySelector(".play") };
    report.panels.push(st);
    const still = panel.traces.world.concat(panel.traces.paths);
    st.moving = [still.length, still.length + 1, still.length + 2];
    st.slider.max = panel.t.length - 1;
    st.slider.addEventListener("input", () => setFrame(p, Number(st.slider.value)));
    st.button.addEventListener("click", () => play(p));
    root.querySelectorAll(".violation").forEach((el) =>
      el.addEventListener("click", () => select(p, Number(el.dataset.index))));
    const [tlTraces, tlLayout] = timelineFigure(panel);
    return Promise.all([
      Plotly.newPlot(st.plot, still.concat(movingTraces(panel, 0)), plotLayout(panel), CONFIG),
      Plotly.newPlot(st.timeline, tlTraces, tlLayout, CONFIG),
    ]).then(() => {
      st.timeline.on("plotly_click", (ev) => {
        const pt = ev.points[0];
        if (pt.data.name === "violations") select(p, pt.customdata);
        else if (pt.data.type === "scatter") setFrame(p, frameAt(p, pt.x));  // a bar's x is its length
      });
    });
  });
  // drawn: the frame after the plots' promises resolve is the first one painted with everything
  Promise.all(drawn).then(() => requestAnimationFrame(() => requestAnimationFrame(() => {
    report.drawnMs = performance.now();
    report.ready = true;
  })));
})();
