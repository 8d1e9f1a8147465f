/* antmorph dashboard: the charts (uPlot) and the live updates of each page.
   Every update asks the server what changed (a run: the generations after the last one it
   has; a list: its rows, answered 204 when they are what the page shows) and patches the
   page in place; nothing is reloaded. No input of this page reaches the server but the
   filters of its GET forms. */
(function () {
  "use strict";

  var COLORS = ["#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b",
                "#e377c2", "#7f7f7f", "#bcbd22", "#17becf"];

  function byId(id) { return document.getElementById(id); }

  function readJSON(id) {
    var node = byId(id);
    return node ? JSON.parse(node.textContent) : null;
  }

  function duration(s) {
    if (s === null || s === undefined || !isFinite(s)) return "-";
    s = Math.max(0, Math.round(s));
    var d = Math.floor(s / 86400), h = Math.floor((s % 86400) / 3600),
        m = Math.floor((s % 3600) / 60), r = s % 60;
    if (d) return d + " d " + h + " h";
    if (h) return h + " h " + m + " min";
    if (m) return m + " min " + r + " s";
    return r + " s";
  }

  /* generations are whole numbers: no tick at 0.5 */
  var GEN_AXIS = { label: "generation", incrs: [1, 2, 5, 10, 20, 50, 100, 200, 500, 1000, 2000, 5000] };
  function precise(u, values) { return values.map(function (v) { return v === null ? "" : +v.toPrecision(4); }); }

  function width(node) {
    return Math.max(280, Math.floor(node.getBoundingClientRect().width || 600));
  }

  function poll(every, step) {
    var busy = false;
    function tick() {
      if (busy || document.hidden) return;
      busy = true;
      step().catch(function () { /* the server restarting: the next tick tries again */ })
        .then(function () { busy = false; });
    }
    return setInterval(tick, every);
  }

  function getJSON(url) {
    return fetch(url, { credentials: "same-origin", cache: "no-store" }).then(function (r) {
      if (r.status === 204) return null;
      if (!r.ok) throw new Error(r.status + " " + url);
      return r.json();
    });
  }

  /* Where a merge's label goes: the first of (full label, then without its inertia) × (right
     of its line, then left of it) that stays inside the plot, or the short one pushed inside;
     then the first row of labels where it overlaps none (a phone's narrow plot puts merges 200
     generations apart within a label's width of each other). Boxes are [left, right, row] in
     canvas pixels. */
  function placeLabel(ctx, texts, x, plotLeft, plotRight, rows) {
    var pad = 4 * devicePixelRatio, gap = 6 * devicePixelRatio, box = null, text = null;
    texts.some(function (t) {
      var w = ctx.measureText(t).width;
      return [[x + pad, x + pad + w], [x - pad - w, x - pad]].some(function (b) {
        if (b[0] < plotLeft || b[1] > plotRight) return false;
        box = b; text = t; return true;
      });
    });
    if (box === null) {
      text = texts[texts.length - 1];
      var w = ctx.measureText(text).width;
      var start = Math.max(plotLeft, Math.min(x + pad, plotRight - w));
      box = [start, start + w];
    }
    var row = 0;
    while ((rows[row] || []).some(function (b) { return box[0] < b[1] + gap && b[0] < box[1] + gap; })) row += 1;
    (rows[row] = rows[row] || []).push(box);
    return { text: text, box: [box[0], box[1], row] };
  }

  /* merges as dashed vertical lines, labelled "384→64 (0.12)"; returns the plot's edges and
     each drawn label's box */
  function mergeLines(merges) {
    return function (u) {
      var boxes = [], rows = [];
      var ctx = u.ctx, top = u.bbox.top, bottom = u.bbox.top + u.bbox.height;
      var plotLeft = u.bbox.left, plotRight = u.bbox.left + u.bbox.width;
      ctx.save();
      ctx.font = (11 * devicePixelRatio) + "px sans-serif";
      ctx.textAlign = "left";  /* set here: uPlot leaves the canvas right-aligned from its axes */
      ctx.lineWidth = 1;
      ctx.strokeStyle = "#555";
      ctx.setLineDash([5, 4]);
      merges.forEach(function (m) {
        var x = Math.round(u.valToPos(m.generation + 0.5, "x", true));
        if (x < plotLeft || x > plotRight) return;
        ctx.beginPath(); ctx.moveTo(x, top); ctx.lineTo(x, bottom); ctx.stroke();
        var short = m.rules_before + "\u2192" + m.rules_after;
        var texts = m.inertia === null ? [short] : [short + " (" + m.inertia.toPrecision(3) + ")", short];
        var placed = placeLabel(ctx, texts, x, plotLeft, plotRight, rows);
        var y = top + (14 + 13 * placed.box[2]) * devicePixelRatio;
        ctx.fillStyle = "rgba(255, 255, 255, 0.8)";  /* legible over the curves */
        ctx.fillRect(placed.box[0] - 1, y - 10 * devicePixelRatio, placed.box[1] - placed.box[0] + 2, 13 * devicePixelRatio);
        ctx.fillStyle = "#333";
        ctx.fillText(placed.text, placed.box[0], y);
        boxes.push(placed.box.map(Math.round));
      });
      ctx.restore();
      return { plot: [plotLeft, plotRight], boxes: boxes };
    };
  }

  function blank(u, values) { return values.map(function () { return ""; }); }

  /* The generations' x range, reaching back to a merge stored just before the first of them:
     a branch's own opening merge (`branch --from-generation 599 --merge-at 600` merges after
     599 and stores from 600), whose line would otherwise fall half a generation left of the
     chart. */
  function generationRange(merges, min, max) {
    if (min === null || max === null) return [min, max];
    merges.forEach(function (m) { if (m.generation + 1 === min) min = m.generation; });
    return min === max ? [min - 1, max + 1] : [min, max];
  }

  /* -- a run -------------------------------------------------------------------------- */

  function runPage() {
    var live = readJSON("curves-data");
    if (!live) return;
    var cols = live.columns, merges = live.merges, last = live.last;
    var fitNode = byId("fitness-chart"), esNode = byId("es-chart");
    function fitData() { return [cols.generation, cols.fitness_mean, cols.fitness_max, cols.fitness_min]; }
    function esData() { return [cols.generation, cols.sigma, cols.learning_rate]; }
    function xScale() {  /* one for each chart: the two share their x range, not an object */
      return { time: false, range: function (u, min, max) { return generationRange(merges, min, max); } };
    }
    var fitness = new uPlot({
      width: width(fitNode), height: 320, title: "population fitness",
      scales: { x: xScale() },
      axes: [GEN_AXIS, { label: "fitness", size: 70 },  /* the ES chart's margins: generations align */
        { side: 1, label: " ", size: 80, grid: { show: false }, ticks: { show: false }, values: blank }],
      series: [{ label: "generation" },
        { label: "mean", stroke: COLORS[0], width: 2 },
        { label: "max", stroke: COLORS[1] },
        { label: "min", stroke: "#aaa" }],
      hooks: { draw: [function (u) {
        var labels = mergeLines(merges)(u);
        fitNode.dataset.mergeLines = labels.boxes.length;
        fitNode.dataset.mergeLabels = JSON.stringify(labels);
      }] }
    }, fitData(), fitNode);
    var es = new uPlot({
      width: width(esNode), height: 200, title: "ES step size and learning rate",
      scales: { x: xScale() },
      axes: [GEN_AXIS, { scale: "sigma", label: "\u03c3", size: 70, values: precise },
        { scale: "lr", label: "learning rate", side: 1, grid: { show: false }, size: 80, values: precise }],
      series: [{ label: "generation" },
        { label: "\u03c3", stroke: COLORS[2], scale: "sigma" },
        { label: "learning rate", stroke: COLORS[3], scale: "lr" }]
    }, esData(), esNode);
    fitNode.dataset.points = cols.generation.length;
    window.antmorphCharts = { fitness: fitness, es: es };

    window.addEventListener("resize", function () {
      fitness.setSize({ width: width(fitNode), height: 320 });
      es.setSize({ width: width(esNode), height: 200 });
    });

    var stateNode = byId("run-state"), progress = byId("run-progress"), eta = byId("run-eta");
    var stale = byId("stale-note");
    poll(+fitNode.dataset.poll || 1000, function () {
      return getJSON("/api/runs/" + live.id + "/curves?after=" + last).then(function (got) {
        if (!got) return;
        stateNode.innerHTML = "";
        var badge = document.createElement("span");
        badge.className = "state state-" + got.state.toLowerCase();
        badge.textContent = got.state;
        stateNode.appendChild(badge);
        if (stale) stale.hidden = got.state !== "STALE";
        progress.textContent = got.generations_done + (got.generations ? "/" + got.generations : "") + " generations";
        eta.textContent = duration(got.eta_s);
        var grew = got.columns.generation.length > 0 || got.merges.length !== merges.length;
        Object.keys(cols).forEach(function (k) {
          Array.prototype.push.apply(cols[k], got.columns[k]);
        });
        merges = got.merges;
        last = got.last;
        if (grew) {
          fitness.setData(fitData());
          es.setData(esData());
          fitNode.dataset.points = cols.generation.length;
        }
      });
    });
  }

  /* -- lists that follow the database ------------------------------------------------- */

  function followRows(url, every, target, after) {
    var stamp = "";
    poll(every, function () {
      var sep = url.indexOf("?") < 0 ? "?" : "&";
      return getJSON(url + sep + "stamp=" + stamp).then(function (got) {
        if (!got) return;
        if (stamp) target.innerHTML = got.html;
        stamp = got.stamp;
        if (after) after(got);
      });
    });
  }

  function runsPage() {
    var table = byId("runs");
    if (!table) return;
    var count = byId("run-count");
    followRows("/runs/rows" + window.location.search, +table.dataset.poll, byId("runs-rows"),
      function (got) {
        count.textContent = count.textContent.replace(/^\d+/, String(got.count));
      });
  }

  function studyPage() {
    var box = byId("study-live");
    if (!box) return;
    followRows("/studies/" + encodeURIComponent(box.dataset.name) + "/live",
      +box.dataset.poll, box);
  }

  /* -- several models ----------------------------------------------------------------- */

  function curvesPage() {
    var data = readJSON("models-data"), node = byId("models-chart");
    if (!data || !node || !data.models.length) return;
    var mode = byId("curves-mode"), chart = null;
    var length = Math.max.apply(null, data.models.map(function (m) { return m.generation.length; }));
    var x = []; for (var i = 0; i < length; i++) x.push(i);
    function pad(values) {
      var out = values.slice(); while (out.length < length) out.push(null); return out;
    }
    function build() {
      var series = [{ label: "generation" }], columns = [x], bands = [];
      data.models.forEach(function (m, k) {
        var color = COLORS[k % COLORS.length];
        if (mode.value === "each") {
          m.each.forEach(function (run, j) {
            series.push({ label: m.label + " · " + m.runs[j].name, stroke: color, width: 1 });
            columns.push(pad(run));
          });
          return;
        }
        var hi = m.mean.map(function (v, j) { return v === null || m.std[j] === null ? v : v + m.std[j]; });
        var lo = m.mean.map(function (v, j) { return v === null || m.std[j] === null ? v : v - m.std[j]; });
        series.push({ label: m.label + " (" + m.runs.length + " runs)", stroke: color, width: 2 });
        columns.push(pad(m.mean));
        series.push({ label: m.label + " +sd", stroke: color, width: 0, points: { show: false }, band: true });
        columns.push(pad(hi));
        series.push({ label: m.label + " \u2212sd", stroke: color, width: 0, points: { show: false }, band: true });
        columns.push(pad(lo));
        var top = columns.length - 2, bottom = columns.length - 1;
        bands.push({ series: [top, bottom], fill: color + "33" });
      });
      if (chart) chart.destroy();
      chart = new uPlot({
        width: width(node), height: 380, title: "population mean fitness",
        scales: { x: { time: false } }, bands: bands,
        axes: [GEN_AXIS, { label: "fitness", size: 60 }],
        series: series
      }, columns, node);
      var rows = chart.root.querySelectorAll(".u-legend .u-series");
      series.forEach(function (s, i) {  /* the bands' edges need no legend of their own */
        if (s.band && rows[i]) rows[i].style.display = "none";
      });
      node.dataset.series = series.length - 1;
      window.antmorphCharts = { models: chart, columns: columns, series: series };
    }
    build();
    mode.addEventListener("change", build);
    window.addEventListener("resize", function () { chart.setSize({ width: width(node), height: 380 }); });

    function save(href, name) {
      var a = document.createElement("a");
      a.href = href; a.download = name; document.body.appendChild(a); a.click(); a.remove();
    }
    byId("export-png").addEventListener("click", function (e) {
      e.preventDefault();
      save(chart.ctx.canvas.toDataURL("image/png"), "antmorph-curves.png");
    });
    byId("export-svg").addEventListener("click", function (e) {
      e.preventDefault();
      var c = window.antmorphCharts, W = 900, H = 420, L = 60, B = 40;
      var ys = [];
      c.columns.slice(1).forEach(function (col) { col.forEach(function (v) { if (v !== null) ys.push(v); }); });
      var lo = Math.min.apply(null, ys), hi = Math.max.apply(null, ys);
      if (hi === lo) { hi += 1; lo -= 1; }
      function px(g) { return L + g / Math.max(1, length - 1) * (W - L - 10); }
      function py(v) { return H - B - (v - lo) / (hi - lo) * (H - B - 10); }
      var parts = ['<svg xmlns="http://www.w3.org/2000/svg" width="' + W + '" height="' + H + '" font-family="sans-serif" font-size="12">',
        '<rect width="100%" height="100%" fill="white"/>',
        '<line x1="' + L + '" y1="' + (H - B) + '" x2="' + (W - 10) + '" y2="' + (H - B) + '" stroke="black"/>',
        '<line x1="' + L + '" y1="10" x2="' + L + '" y2="' + (H - B) + '" stroke="black"/>',
        '<text x="' + (W / 2) + '" y="' + (H - 8) + '" text-anchor="middle">generation</text>',
        '<text x="' + (L - 6) + '" y="' + py(hi) + '" text-anchor="end">' + hi.toFixed(0) + '</text>',
        '<text x="' + (L - 6) + '" y="' + py(lo) + '" text-anchor="end">' + lo.toFixed(0) + '</text>'];
      c.series.slice(1).forEach(function (s, k) {
        if (!s.width) return;
        var pts = [];
        c.columns[k + 1].forEach(function (v, g) { if (v !== null) pts.push(px(g).toFixed(1) + "," + py(v).toFixed(1)); });
        parts.push('<polyline fill="none" stroke-width="' + s.width + '" stroke="' + s.stroke + '" points="' + pts.join(" ") + '"/>');
      });
      parts.push("</svg>");
      var text = parts.join("\n");
      save(URL.createObjectURL(new Blob([text], { type: "image/svg+xml" })), "antmorph-curves.svg");
    });
  }

  var pages = { run: runPage, runs: runsPage, study: studyPage, curves: curvesPage };
  var start = pages[document.body.dataset.page];
  if (start) start();
})();
