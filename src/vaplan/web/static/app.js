/* vaplan console front end: vanilla JS, no dependencies, no build step. */
(function () {
  "use strict";

  const TOKEN = sessionStorage.getItem("vaplan-token");
  const $ = (id) => document.getElementById(id);
  const esc = (s) => String(s == null ? "" : s).replace(/[&<>"']/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" }[c]));
  const fmt = (x, d) => (x == null || !isFinite(x) ? "–" : Number(x).toFixed(d == null ? 2 : d));
  // an expected cost: null (JSON for +inf) is a plan that never finishes, never a number
  const fmtE = (x, d) => (x == null || !Number.isFinite(+x) ? "never finishes" : Number(x).toFixed(d == null ? 2 : d));
  const fmtS = (x) => (x == null ? "–" : (100 * Number(x)).toFixed(1) + "%");
  const fmtP = (x) => (x == null ? "–" : Number(x).toFixed(3));

  const S = {
    info: null, tasks: [], page: "plan",
    planTask: null, plan: null, changes: {}, base: {}, params: {}, whySel: null,
    seq: 0, inflight: null, queued: false, t0: null, timings: [],
    run: null, log: [], draggingAL: false,
    ws: null, wsDelay: 500,
  };

  // ---------------------------------------------------------------- HTTP
  function headers(extra) {
    const h = Object.assign({}, extra || {});
    if (TOKEN) h["Authorization"] = "Bearer " + TOKEN;
    return h;
  }
  async function api(path, opts) {
    opts = opts || {};
    const init = { method: opts.method || "GET", headers: headers(opts.headers) };
    if (opts.json !== undefined) { init.body = JSON.stringify(opts.json); init.headers["Content-Type"] = "application/json"; }
    else if (opts.body !== undefined) init.body = opts.body;
    const r = await fetch(path, init);
    const ct = r.headers.get("content-type") || "";
    const data = ct.includes("json") && !opts.raw ? await r.json() : opts.raw ? await r.blob() : await r.text();
    if (!r.ok) throw new Error((data && data.error) || ("HTTP " + r.status));
    return data;
  }
  function msg(el, text, kind) { const m = $(el); m.textContent = text || ""; m.className = "msg" + (text ? " " + (kind || "error") : ""); }

  // ---------------------------------------------------------------- WebSocket
  function b64url(s) { return btoa(unescape(encodeURIComponent(s))).replace(/\+/g, "-").replace(/\//g, "_").replace(/=+$/, ""); }
  function connect() {
    const proto = location.protocol === "https:" ? "wss:" : "ws:";
    const subs = ["vaplan"];
    if (TOKEN) subs.push("vaplan.bearer." + b64url(TOKEN));
    let ws;
    try { ws = new WebSocket(proto + "//" + location.host + "/ws", subs); } catch (e) { retry(); return; }
    S.ws = ws;
    ws.onopen = () => { S.wsDelay = 500; setConn(true); };
    ws.onclose = () => { if (S.ws === ws) S.ws = null; S.live = false; $("btn-start").disabled = true; setConn(false); retry(); };
    ws.onmessage = (ev) => {
      let m; try { m = JSON.parse(ev.data); } catch (e) { return; }
      if (m.type === "hello") { S.live = true; S.log = []; $("log").innerHTML = ""; applyRun(m.state, true); }
      else if (m.type === "state") applyRun(m.state, false);
      else if (m.type === "log") addLog(m.entry);
      else if (m.type === "plan") onPlan(m.seq, m.plan);
      else if (m.type === "plan_error") onPlanError(m.seq, m.error);
    };
  }
  function retry() { setTimeout(connect, S.wsDelay); S.wsDelay = Math.min(5000, S.wsDelay * 2); }
  function setConn(on) { const c = $("conn"); c.textContent = on ? "live" : "reconnecting"; c.className = "pill " + (on ? "on" : "off"); document.body.dataset.live = on ? "1" : "0"; }

  // ---------------------------------------------------------------- pages
  function showPage() {
    const p = (location.hash || "#plan").slice(1);
    S.page = ["plan", "run", "data"].includes(p) ? p : "plan";
    document.querySelectorAll("section.page").forEach((s) => { s.hidden = s.dataset.page !== S.page; });
    document.querySelectorAll("nav a").forEach((a) => a.classList.toggle("active", a.dataset.page === S.page));
    if (S.page === "data" && !S.dataLoaded) loadData();
  }

  // a task's label in every selector: its name and where it came from (two tasks may share a name)
  const taskLabel = (t) => `${t.name} · ${t.origin} (${t.subtasks} subtasks, ${t.nodes} nodes)`;
  function fillTaskSelect(sel, keep) {
    const cur = keep || sel.value;
    sel.innerHTML = S.tasks.map((t) => `<option value="${esc(t.id)}" title="${esc(taskLabel(t))}">${esc(taskLabel(t))}</option>`).join("");
    if (cur && S.tasks.some((t) => t.id === cur)) sel.value = cur;
  }

  // one task selection shared by the Plan, Run and Data pages (kept for this tab across reloads);
  // the Run page shows the running task while a run is active
  async function selectTask(id) {
    if (!S.tasks.some((t) => t.id === id)) return;
    S.task = id;
    sessionStorage.setItem("vaplan-task", id);
    $("plan-task").value = id; $("data-task").value = id;
    const running = S.run && S.run.status !== "idle";
    if (!running) $("run-task").value = id;
    const jobs = [];
    if (S.planTask !== id) jobs.push(openTask(id));
    if (!running) jobs.push(loadRunLevels(id));
    if (S.dataLoaded) jobs.push(loadData());
    await Promise.all(jobs);
  }

  // ================================================================ PLAN
  async function openTask(id) {
    S.planTask = id; S.changes = {}; S.params = {}; S.whySel = null; S.graphLevel = null;
    $("whatif-list").innerHTML = ""; $("why").innerHTML = '<p class="note">Click a cell of the level table to compare robot and operator at that subtask.</p>'; $("why-title").textContent = "";
    msg("plan-msg", "");
    try {
      const t = await api("/api/tasks/" + encodeURIComponent(id));
      const w = (t.warnings || []).length ? " · " + t.warnings.length + " warning(s)" : "";
      $("plan-meta").textContent = `${t.origin} · ${t.nodes} nodes · ${t.subtasks} switchable subtasks${t.units ? " · cost in " + t.units : ""}${w}`;
      if (t.warnings && t.warnings.length) msg("plan-msg", t.warnings.join(" · "), "info");
      renderPlan(t.plan);
    } catch (e) { msg("plan-msg", e.message); }
  }

  function renderPlan(p) {
    S.plan = p;
    const K = p.levels.length;
    const best = p.optimal_level;
    const opt = p.optimum ? new Set(p.optimum.autonomous) : null;
    const sets = p.levels.map((l) => new Set(l.autonomous));
    // a file with modes of its own: a letter per mode (the legend below the table), coloured by degree
    const legend = p.modes ? Object.fromEntries(p.modes.map((m) => [m.mode, m])) : null;
    const cellOf = (modes, sid, a) => {
      if (!legend) return { cls: a ? "A" : "M", text: a ? "A" : "M", title: "" };
      const m = legend[modes[sid]];
      return { cls: m.kind, text: esc(m.letter), title: ` title="${esc(m.mode)} (degree ${m.degree})" data-mode="${esc(m.mode)}"` };
    };
    const out = [];
    if (legend) out.push(`<caption class="mode-legend" id="mode-legend">${p.modes.map((m) => `<span class="cell ${m.kind}">${esc(m.letter)}</span> ${esc(m.mode)} (${m.degree})`).join(" · ")}</caption>`);
    out.push("<thead><tr><th class=\"sub\">Subtask</th>");
    for (let i = 0; i < K; i++) out.push(`<th class="${i === best ? "optcol" : ""}" title="level ${i}">${i}${i === best ? ' <span class="star">★</span>' : ""}</th>`);
    if (opt) out.push('<th class="gopt" title="global optimum">G</th>');
    out.push("</tr></thead><tbody>");
    p.subtasks.forEach((s) => {
      out.push(`<tr><th class="sub" title="${esc(s.description)}">${esc(s.id)}${s.description ? "<small>" + esc(s.description) + "</small>" : ""}</th>`);
      for (let i = 0; i < K; i++) {
        const c = cellOf(p.levels[i].modes, s.id, sets[i].has(s.id));
        const sel = S.whySel && S.whySel.level === i && S.whySel.subtask === s.id ? " sel" : "";
        out.push(`<td class="c ${c.cls}${i === best ? " optcol" : ""}${sel}" data-l="${i}" data-s="${esc(s.id)}"${c.title}>${c.text}</td>`);
      }
      if (opt) {
        const c = cellOf(p.optimum.modes, s.id, opt.has(s.id));
        out.push(`<td class="gopt"><span class="cell ${c.cls}"${c.title}>${c.text}</span></td>`);
      }
      out.push("</tr>");
    });
    out.push('<tr class="cost"><th class="sub">Cost E</th>');
    for (let i = 0; i < K; i++) out.push(`<td class="${i === best ? "best optcol" : ""}${p.levels[i].expected_cost == null ? " never" : ""}" data-cost="${i}">${p.levels[i].expected_cost == null ? "∞" : fmt(p.levels[i].expected_cost, 1)}</td>`);
    if (opt) out.push(`<td class="gopt">${p.optimum.expected_cost == null ? "∞" : fmt(p.optimum.expected_cost, 1)}</td>`);
    out.push("</tr>");
    out.push('<tr class="success"><th class="sub" title="P(reach a goal) under the plan">P(success)</th>');
    for (let i = 0; i < K; i++) out.push(`<td class="${i === best ? "optcol" : ""}" data-success="${i}">${fmtS(p.levels[i].success_probability)}</td>`);
    if (opt) out.push(`<td class="gopt">${fmtS(p.optimum.success_probability)}</td>`);
    out.push("</tr></tbody>");
    const tbl = $("level-table");
    tbl.innerHTML = out.join("");
    tbl.dataset.rev = String((+tbl.dataset.rev || 0) + 1);
    tbl.dataset.task = p.task || "";
    void tbl.offsetHeight; // layout included in the measured round trip
    markOverflow();
    const clipNote = drawCurve(p);
    const gl = $("graph-level");
    if (S.graphLevel == null || S.graphLevel >= K) S.graphLevel = best;
    gl.innerHTML = p.levels.map((l, i) => `<option value="${i}"${i === S.graphLevel ? " selected" : ""}>${i}${i === best ? " ★" : ""}</option>`).join("");
    drawGraph();
    const units = p.units ? "(" + p.units + ")" : "";
    $("curve-units").textContent = units;
    const n = Object.keys(p.changes || {}).length;
    const never = p.levels.filter((l) => l.expected_cost == null).map((l) => l.level);
    $("curve-note").textContent = `Optimal level ${best}: E = ${fmtE(p.levels[best].expected_cost)}` +
      (p.optimum ? ` · global optimum E = ${fmtE(p.optimum.expected_cost)} (${p.optimum.method}${p.optimum.on_ladder ? ", on the ladder" : ", off the ladder"})` : " · " + (p.optimum_note || "")) +
      (p.convex ? " · convex" : " · not convex") + (n ? ` · ${n} what-if change(s)` : "") +
      (never.length ? ` · never finishes (E = ∞): level${never.length > 1 ? "s" : ""} ${never.join(", ")}` : "") + clipNote;
  }

  // a level table wider than its card scrolls (the G column stays in view); say so
  function markOverflow() {
    const wrap = $("level-table").parentElement;
    wrap.classList.toggle("scrolls", wrap.scrollWidth > wrap.clientWidth + 1);
  }

  // the y scale of the cost curve: linear (one level far above the rest is clipped to the top
  // edge with a marker, so it does not flatten the others) or log; returns {y, ticks, clipAt}
  const CLIP_SHARE = 0.25;
  function clipLimit(vals) {
    // the top values that alone make the others use less than CLIP_SHARE of the height
    const v = vals.slice().sort((a, b) => a - b);
    let cut = v.length;
    while (cut > 2 && cut > Math.ceil(v.length / 2)) {
      const full = v[cut - 1] - v[0], rest = v[cut - 2] - v[0];
      if (full > 0 && rest < CLIP_SHARE * full) cut--; else break;
    }
    return cut < v.length ? v[cut - 1] : null;
  }
  function curveScale(ys, log, top, bottom) {
    if (log) {
      let lo = Math.min.apply(null, ys), hi = Math.max.apply(null, ys);
      if (hi / lo < 1.0001) { hi *= 1.5; lo /= 1.5; }
      const l0 = Math.log10(lo) - 0.04 * Math.log10(hi / lo), l1 = Math.log10(hi) + 0.04 * Math.log10(hi / lo);
      const y = (v) => top + (bottom - top) * (1 - (Math.log10(Math.max(v, 1e-300)) - l0) / (l1 - l0));
      const ticks = [];
      const ms = l1 - l0 < 1.2 ? [1, 2, 3, 4, 5, 6, 7, 8, 9] : [1, 2, 5];  // within a decade: every digit
      for (let k = Math.floor(l0); k <= Math.ceil(l1); k++) ms.forEach((m) => { const t = m * Math.pow(10, k); if (Math.log10(t) >= l0 && Math.log10(t) <= l1) ticks.push(t); });
      return { y: y, ticks: ticks, clipAt: null };
    }
    const clipAt = clipLimit(ys);
    const shown = clipAt == null ? ys : ys.filter((v) => v <= clipAt);
    let lo = Math.min.apply(null, shown), hi = Math.max.apply(null, shown);
    if (hi - lo < 1e-9) { hi += 1; lo -= 1; }
    const pad = (hi - lo) * 0.08; lo = Math.max(0, lo - pad); hi += pad;
    const y = (v) => Math.max(top, top + (bottom - top) * (1 - (v - lo) / (hi - lo)));
    return { y: y, ticks: niceTicks(lo, hi, 5), clipAt: clipAt };
  }

  // the task graph under the selected level's plan (what-if changes included), drawn by the server
  async function drawGraph() {
    const img = $("graph");
    const level = S.graphLevel;
    try {
      const blob = await api(`/api/tasks/${encodeURIComponent(S.planTask)}/graph.svg`, { method: "POST", json: { changes: S.changes, level: level }, raw: true });
      if (level !== S.graphLevel) return; // a newer selection is on its way
      if (img.dataset.url) URL.revokeObjectURL(img.dataset.url);
      img.dataset.url = URL.createObjectURL(blob);
      img.src = img.dataset.url;
      img.dataset.level = String(level);
    } catch (e) { msg("plan-msg", e.message); }
  }
  function selectGraphLevel(level) { S.graphLevel = level; $("graph-level").value = String(level); drawGraph(); }

  function drawCurve(p) {
    const svg = $("curve");
    const W = 520, H = 260, L = 56, R = 16, T = 16, B = 34;
    const fin = (v) => v != null && Number.isFinite(+v);
    const ys = p.levels.map((l) => l.expected_cost).filter(fin);
    if (p.optimum && fin(p.optimum.expected_cost)) ys.push(p.optimum.expected_cost);
    if (!ys.length) ys.push(0, 1);
    const logOk = ys.every((v) => v > 0);
    $("curve-log").disabled = !logOk;
    $("curve-log").parentElement.title = logOk ? "logarithmic cost axis" : "a cost of 0: no log scale";
    const log = logOk && $("curve-log").checked;
    const sc = curveScale(ys, log, T, H - B);
    const y = sc.y;
    const above = (v) => sc.clipAt != null && v > sc.clipAt;
    svg.dataset.scale = log ? "log" : "linear";
    const n = p.levels.length;
    const x = (i) => L + (n === 1 ? (W - L - R) / 2 : (i * (W - L - R)) / (n - 1));
    const o = [];
    sc.ticks.forEach((t) => o.push(`<line class="gridline" x1="${L}" x2="${W - R}" y1="${y(t)}" y2="${y(t)}"/><text class="ytick" x="${L - 6}" y="${y(t) + 4}" text-anchor="end">${+t.toFixed(2)}</text>`));
    o.push(`<line class="axis" x1="${L}" x2="${W - R}" y1="${H - B}" y2="${H - B}"/><line class="axis" x1="${L}" x2="${L}" y1="${T}" y2="${H - B}"/>`);
    if (sc.clipAt != null) o.push(`<path class="axisbreak" d="M${L - 5} ${T + 7} l10 -4 M${L - 5} ${T + 11} l10 -4"/>`);
    const step = Math.max(1, Math.ceil(n / 16));
    for (let i = 0; i < n; i += step) o.push(`<text x="${x(i)}" y="${H - B + 15}" text-anchor="middle">${i}</text>`);
    o.push(`<text x="${(L + W - R) / 2}" y="${H - 3}" text-anchor="middle">autonomy level</text>`);
    o.push(`<text x="12" y="${(T + H - B) / 2}" text-anchor="middle" transform="rotate(-90 12 ${(T + H - B) / 2})">E(start)${p.units ? " [" + esc(p.units) + "]" : ""}${log ? ", log" : ""}</text>`);
    if (p.optimum && fin(p.optimum.expected_cost) && !above(p.optimum.expected_cost)) {
      const gy = y(p.optimum.expected_cost);
      o.push(`<line class="gline" x1="${L}" x2="${W - R}" y1="${gy}" y2="${gy}"/><text class="glabel" x="${W - R - 4}" y="${gy - 5}" text-anchor="end">global optimum ${fmt(p.optimum.expected_cost)}</text>`);
    }
    // a plan that never finishes has no point on the curve: a mark at the top edge instead
    const seg = [];
    let cur = [];
    p.levels.forEach((l, i) => { if (fin(l.expected_cost)) cur.push(x(i) + "," + y(l.expected_cost)); else { if (cur.length) seg.push(cur); cur = []; } });
    if (cur.length) seg.push(cur);
    seg.forEach((pts) => o.push(`<polyline class="curve" points="${pts.join(" ")}"/>`));
    const r = n > 40 ? 2 : 4;
    p.levels.forEach((l, i) => {
      if (!fin(l.expected_cost)) { o.push(`<text class="never" x="${x(i)}" y="${T + 10}" text-anchor="middle">∞<title>level ${i}: never finishes</title></text>`); return; }
      const tip = `<title>level ${i}: ${fmt(l.expected_cost)}${l.success_probability != null ? ", P(success) " + fmtS(l.success_probability) : ""}${above(l.expected_cost) ? " (above the scale)" : ""}</title>`;
      if (above(l.expected_cost)) {  // clipped: a marker at the top edge with its value
        const xi = x(i), anchor = xi > W - R - 30 ? "end" : xi < L + 30 ? "start" : "middle";
        o.push(`<g class="clip" data-level="${i}"><path d="M${xi - 6} ${T + 8} L${xi} ${T - 2} L${xi + 6} ${T + 8} Z"/><text class="cliplabel" x="${xi + (anchor === "end" ? -8 : anchor === "start" ? 8 : 0)}" y="${T + 20}" text-anchor="${anchor}">${fmt(l.expected_cost, 1)} ↑</text>${tip}</g>`);
        return;
      }
      o.push(`<circle class="pt${i === p.optimal_level ? " best" : ""}" data-level="${i}" cx="${x(i)}" cy="${y(l.expected_cost)}" r="${i === p.optimal_level ? r + 2.5 : r}">${tip}</circle>`);
    });
    const b = p.optimal_level;
    const yb = fin(p.levels[b].expected_cost) ? y(p.levels[b].expected_cost) : null;
    const by = yb == null ? T + 24 : yb + 20 <= H - B - 4 ? yb + 20 : yb - 12;  // below the point, or above it near the axis
    o.push(`<text class="blabel" x="${x(b)}" y="${by}" text-anchor="middle">★ level ${b}: ${fmtE(p.levels[b].expected_cost)}</text>`);
    svg.innerHTML = o.join("");
    const clipped = p.levels.filter((l) => fin(l.expected_cost) && above(l.expected_cost));
    return clipped.length ? ` · above the scale: ${clipped.map((l) => `level ${l.level} (E = ${fmt(l.expected_cost, 1)})`).join(", ")}, marked ↑; the log scale shows every level` : "";
  }
  function niceTicks(lo, hi, n) {
    const span = hi - lo, raw = span / n, mag = Math.pow(10, Math.floor(Math.log10(raw)));
    const st = [1, 2, 5, 10].map((m) => m * mag).find((s) => s >= raw) || raw;
    const out = []; for (let t = Math.ceil(lo / st) * st; t <= hi + 1e-9; t += st) out.push(t);
    return out;
  }

  // what-if: coalesce slider moves, one request in flight, newest wins
  function requestReplan() {
    S.t0 = performance.now();
    if (S.inflight !== null) { S.queued = true; return; }
    sendReplan();
  }
  function sendReplan() {
    S.queued = false;
    const seq = ++S.seq;
    S.inflight = seq;
    S.sentAt = S.t0;
    const body = { type: "whatif", seq: seq, task: S.planTask, changes: S.changes };
    if (S.ws && S.ws.readyState === 1) S.ws.send(JSON.stringify(body));
    else api("/api/tasks/" + encodeURIComponent(S.planTask) + "/plan", { method: "POST", json: { changes: S.changes } })
      .then((p) => onPlan(seq, p)).catch((e) => onPlanError(seq, e.message));
  }
  function onPlan(seq, p) {
    if (seq !== S.inflight) return;
    S.inflight = null;
    if (S.queued) { sendReplan(); return; }
    if (p.task !== S.planTask) return;
    msg("plan-msg", "");
    renderPlan(p);
    const dt = performance.now() - S.sentAt;
    S.timings.push(dt);
    $("replan-ms").textContent = `re-planned in ${dt.toFixed(0)} ms`;
    if (S.whySel) loadWhy(S.whySel.level, S.whySel.subtask, true);
  }
  function onPlanError(seq, e) {
    if (seq !== S.inflight) return;
    S.inflight = null;
    if (S.queued) { sendReplan(); return; }
    msg("plan-msg", e);
  }

  function addParam(p) {
    if (S.params[p.path]) return;
    S.params[p.path] = p;
    if (!(p.path in S.base)) S.base[p.path] = p.value;
    const row = document.createElement("div");
    row.className = "param";
    row.dataset.path = p.path;
    const cur = p.path in S.changes ? S.changes[p.path] : p.value;
    row.innerHTML = `<code title="${esc(p.path)}">${esc(p.path)}</code><input type="range" min="${p.min}" max="${p.max}" step="${p.step}" value="${cur}" aria-label="${esc(p.path)}"><output>${fmtVal(p, cur)}</output><button title="reset" type="button">↺</button>`;
    const inp = row.querySelector("input"), outp = row.querySelector("output");
    inp.addEventListener("input", () => {
      const v = parseFloat(inp.value);
      outp.textContent = fmtVal(p, v);
      if (Math.abs(v - S.base[p.path]) < 1e-12) delete S.changes[p.path]; else S.changes[p.path] = v;
      row.classList.toggle("changed", p.path in S.changes);
      requestReplan();
    });
    row.querySelector("button").addEventListener("click", () => {
      delete S.changes[p.path]; inp.value = S.base[p.path]; outp.textContent = fmtVal(p, S.base[p.path]);
      row.classList.remove("changed"); requestReplan();
    });
    $("whatif-list").appendChild(row);
  }
  function fmtVal(p, v) { return p.kind === "p" ? Number(v).toFixed(3) : Number(v).toFixed(2); }

  let searchTimer = null;
  function searchParams() {
    clearTimeout(searchTimer);
    searchTimer = setTimeout(async () => {
      const q = $("param-q").value.trim();
      const box = $("param-results");
      if (!q || !S.planTask) { box.innerHTML = ""; return; }
      try {
        const r = await api(`/api/tasks/${encodeURIComponent(S.planTask)}/params?q=${encodeURIComponent(q)}`);
        box.innerHTML = r.params.map((p, i) => `<div data-i="${i}">${esc(p.path)} = ${fmtVal(p, p.value)}</div>`).join("") || '<div class="note">no match</div>';
        box.querySelectorAll("div[data-i]").forEach((d) => d.addEventListener("click", () => { addParam(r.params[+d.dataset.i]); box.innerHTML = ""; $("param-q").value = ""; }));
      } catch (e) { box.innerHTML = ""; msg("plan-msg", e.message); }
    }, 150);
  }

  async function loadWhy(level, subtask, quiet) {
    S.whySel = { level: level, subtask: subtask };
    if (S.graphLevel !== level) selectGraphLevel(level);
    document.querySelectorAll("#level-table td.sel").forEach((td) => td.classList.remove("sel"));
    const td = document.querySelector(`#level-table td.c[data-l="${level}"][data-s="${CSS.escape(subtask)}"]`);
    if (td) td.classList.add("sel");
    try {
      const w = await api(`/api/tasks/${encodeURIComponent(S.planTask)}/why`, { method: "POST", json: { level: level, subtask: subtask, changes: S.changes } });
      renderWhy(w, quiet);
    } catch (e) { $("why").innerHTML = `<p class="msg error">${esc(e.message)}</p>`; }
  }
  function renderWhy(w, quiet) {
    $("why-title").textContent = `${w.subtask} at level ${w.level}`;
    const u = w.units ? " " + esc(w.units) : "";
    const o = [];
    if (w.options) { renderWhyModes(w, u, o); whyParams(w, quiet, o); return; }
    o.push(`<div><b>${esc(w.subtask)}</b> ${esc(w.description)} runs <span class="cell ${w.mode}">${w.mode === "A" ? "autonomously" : "manually"}</span> at level ${w.level}.</div>`);
    w.nodes.forEach((n) => {
      o.push(`<h3>node ${esc(n.node)}</h3><table><thead><tr><th></th><th>robot (A)</th><th>operator (M)</th></tr></thead><tbody>`);
      const a = n.autonomous, m = n.manual;
      o.push(`<tr><td>success p</td><td>${a ? fmtP(a.p) : "–"}</td><td>${m ? fmtP(m.p) : "–"}</td></tr>`);
      o.push(`<tr><td>cost</td><td>${a ? fmt(a.cost) : "–"}</td><td>${m ? fmt(m.cost) : "–"}</td></tr>`);
      const fc = (md) => md ? md.groups.map((g) => fmt(g.failure_cost)).join(" / ") : "–";
      o.push(`<tr><td>failure cost</td><td>${fc(a)}</td><td>${fc(m)}</td></tr></tbody></table>`);
    });
    const better = w.delta < 0;
    if (w.delta == null) {
      o.push(`<div class="verdict">E now ${fmtE(w.expected_cost)}${w.expected_cost == null ? "" : u}; switching to <b>${w.switch_to === "A" ? "autonomous" : "manual"}</b> gives ${fmtE(w.expected_cost_switched)}${w.expected_cost_switched == null ? "" : u}.</div>`);
    } else {
      o.push(`<div class="verdict">E now ${fmt(w.expected_cost)}${u}; switching to <b>${w.switch_to === "A" ? "autonomous" : "manual"}</b> gives ${fmt(w.expected_cost_switched)}${u}: <span class="${better ? "better" : "worse"}">${w.delta >= 0 ? "+" : ""}${fmt(w.delta)}${u}</span> ${Math.abs(w.delta) < 1e-9 ? "(no change: the node is not reached under this plan)" : better ? "(better)" : "(worse)"}.</div>`);
    }
    whyParams(w, quiet, o);
  }
  // a subtask of a file with modes of its own: every mode it offers, E(start) if the level ran it
  // there, and per node what each mode costs and which mode the node runs under each choice
  function renderWhyModes(w, u, o) {
    const cur = w.options.find((x) => x.current);
    o.push(`<div><b>${esc(w.subtask)}</b> ${esc(w.description)} runs <span class="cell ${cur.degree === 1 ? "A" : cur.degree === 0 ? "M" : "X"}">${esc(cur.letter)}</span> ${esc(w.mode_name)} at level ${w.level}.</div>`);
    o.push('<table class="why-modes"><thead><tr><th>mode</th><th>degree</th><th>E if chosen</th><th>change</th></tr></thead><tbody>');
    w.options.forEach((x) => {
      const d = x.delta == null ? "–" : x.current ? "(now)" : `<span class="${x.delta < 0 ? "better" : "worse"}">${x.delta >= 0 ? "+" : ""}${fmt(x.delta)}${u}</span>`;
      o.push(`<tr data-mode="${esc(x.mode)}"${x.current ? ' class="now"' : ""}><td><span class="cell ${x.degree === 1 ? "A" : x.degree === 0 ? "M" : "X"}">${esc(x.letter)}</span> ${esc(x.mode)}</td><td>${x.degree}</td><td>${fmtE(x.expected_cost)}${x.expected_cost == null ? "" : u}</td><td>${d}</td></tr>`);
    });
    o.push("</tbody></table>");
    w.nodes.forEach((n) => {
      const names = Object.keys(n.modes);
      o.push(`<h3>node ${esc(n.node)}</h3><table><thead><tr><th></th>${names.map((m) => `<th>${esc(m)}</th>`).join("")}</tr></thead><tbody>`);
      o.push(`<tr><td>success p</td>${names.map((m) => `<td>${fmtP(n.modes[m].p)}</td>`).join("")}</tr>`);
      o.push(`<tr><td>cost</td>${names.map((m) => `<td>${fmt(n.modes[m].cost)}</td>`).join("")}</tr>`);
      o.push(`<tr><td>failure cost</td>${names.map((m) => `<td>${n.modes[m].groups.map((g) => fmt(g.failure_cost)).join(" / ")}</td>`).join("")}</tr></tbody></table>`);
      const other = Object.entries(n.runs).filter(([c, r]) => c !== r);
      if (other.length) o.push(`<div class="note">Not offered here, so the nearest in degree runs: ${other.map(([c, r]) => `${esc(c)} → ${esc(r)}`).join(", ")}.</div>`);
    });
  }
  function whyParams(w, quiet, o) {
    o.push('<div class="note">Edit these parameters (what-if):</div><div class="row" id="why-params"></div>');
    $("why").innerHTML = o.join("");
    const box = $("why-params");
    w.nodes.forEach((n) => n.params.forEach((p) => {
      const b = document.createElement("button");
      b.type = "button"; b.textContent = p.path.replace("nodes." + n.node + ".", n.node + ": ");
      b.title = p.path; b.dataset.path = p.path;
      b.addEventListener("click", () => addParam(p));
      box.appendChild(b);
    }));
    if (!quiet) $("why-card").scrollIntoView({ block: "nearest" });
  }

  async function upload(file) {
    msg("plan-msg", "");
    if (S.info && file.size > S.info.max_upload) { msg("plan-msg", `${file.name}: ${file.size} bytes exceeds the upload limit of ${S.info.max_upload} bytes`); return; }
    try {
      const t = await api("/api/tasks?name=" + encodeURIComponent(file.name), { method: "POST", body: file, headers: { "Content-Type": "application/octet-stream" } });
      await refreshTasks();
      await selectTask(t.id);
      msg("plan-msg", `Opened ${file.name}`, "info");
    } catch (e) { msg("plan-msg", e.message); }
  }

  async function downloadPlan() {
    if (!S.plan) return;
    try {
      const blob = await api(`/api/tasks/${encodeURIComponent(S.planTask)}/plan.json`, { method: "POST", json: { changes: S.changes, level: S.plan.optimal_level }, raw: true });
      const a = document.createElement("a");
      a.href = URL.createObjectURL(blob);
      a.download = (S.plan.name || "plan").replace(/[^A-Za-z0-9_-]+/g, "_") + "-plan.json";
      document.body.appendChild(a); a.click(); a.remove();
      setTimeout(() => URL.revokeObjectURL(a.href), 1000);
    } catch (e) { msg("plan-msg", e.message); }
  }

  // ================================================================ RUN
  function applyRun(s, hello) {
    if (!hello && S.run && (s.rev || 0) < (S.run.rev || 0)) return; // a stale copy (HTTP reply after a push)
    S.run = s;
    if (hello && s.log) s.log.forEach(addLog);
    const pill = $("run-pill");
    const holding = s.status === "holding";
    const mode = s.status === "idle" ? null : s.mode;
    pill.textContent = s.status === "idle" ? "executive idle" : (holding ? "HOLDING" : (mode ? mode.toUpperCase() : s.status));
    pill.className = "pill" + (holding ? " hold" : mode === "autonomous" ? " auto" : mode === "manual" ? " manual" : "");
    const ind = $("mode-indicator");
    const label = !mode ? (s.status === "idle" ? "IDLE" : "STARTING") : mode === "fixed" ? "FIXED STEP" : mode.toUpperCase();
    ind.textContent = label;
    ind.className = "mode " + (mode || "idle") + (holding ? " holding" : "");
    ind.dataset.mode = mode || "idle";
    $("hold-banner").hidden = !holding;
    $("current").innerHTML = s.status === "idle" ? (s.last_result ? `Last trial: ${esc(s.last_result.result)}, cost ${fmt(s.last_result.cost)}` : "No run active.") :
      `${esc(s.subtask || s.node || "starting…")}${s.description ? " – " + esc(s.description) : ""}<small>node ${esc(s.node || "–")} · trial ${s.trial}/${s.trials}${s.attempt > 1 ? " · attempt " + s.attempt : ""}</small>`;
    const active = s.status !== "idle";
    $("btn-start").disabled = active || !s.available || !S.live; // the server starts a run only with a console connected
    $("btn-hold").disabled = !active || holding;
    $("btn-resume").disabled = !holding;
    $("btn-stop").disabled = !active;
    if (!s.available) msg("run-msg", "No executive attached. Start the console with --demo for a simulated robot.", "info");
    $("run-policy").textContent = s.policy ? policyName(s.policy) : "–";
    const rt = $("run-task");
    rt.disabled = active;
    if (active && s.task && rt.value !== s.task) rt.value = s.task;
    else if (!active && S.task && rt.value !== S.task) { rt.value = S.task; loadRunLevels(S.task); }
    $("run-trial").textContent = s.trial_id ? `${s.trial_id} (${s.trial}/${s.trials})` : "–";
    $("run-last").textContent = s.last_result ? `${s.last_result.result}, cost ${fmt(s.last_result.cost)}` : "–";
    // A_L
    const sl = $("al-slider");
    if (s.a_l_max != null && active) { sl.max = s.a_l_max; $("al-max").textContent = s.a_l_max; }
    if (!S.draggingAL && s.a_l_pending != null && active) sl.value = s.a_l_pending;
    alText();
    const rk = s.ranking || [];
    $("al-ranking").innerHTML = rk.length ? "rank: " + rk.map((r, i) => `<span class="${i < (s.a_l == null ? -1 : s.a_l) ? "on" : ""}">${i + 1}. ${esc(r)}</span>`).join("") : "";
    // mixed-initiative proposal
    const pr = s.proposal;
    $("proposal-card").hidden = !pr;
    $("proposal-card").dataset.proposal = pr ? pr.id : "";
    if (pr) {
      $("proposal-text").textContent = pr.text;
      $("proposal-left").textContent = pr.deadline ? `(${pr.on_timeout === "apply" ? "applies" : "declined"} without an answer in ${Math.max(0, Math.round(pr.deadline - Date.now() / 1000))} s)` : "";
    }
    // prompt
    const p = s.prompt;
    $("prompt-body").hidden = !p; $("prompt-empty").hidden = !!p || !!(s.status !== "idle" && s.teleop);
    $("prompt-card").classList.toggle("waiting", !!p);
    if (p) {
      $("prompt-text").innerHTML = `Perform <b>${esc(p.subtask || p.node)}</b>${p.description ? " – " + esc(p.description) : ""} at node <code>${esc(p.node)}</code>${p.retry ? ` (retry ${p.retry})` : ""}, then report.`;
      const sel = $("prompt-successor");
      if (sel.dataset.prompt !== p.id) {
        sel.innerHTML = p.successors.map((x) => `<option>${esc(x)}</option>`).join("");
        sel.dataset.prompt = p.id;
        document.dispatchEvent(new CustomEvent("vaplan:prompt", { detail: p }));
      }
      $("prompt-succ-label").hidden = p.successors.length < 2;
    }
    $("prompt-card").dataset.prompt = p ? p.id : "";
    teleop(s.status === "idle" ? null : s.teleop);
  }
  // a provider's teleoperation widget (e.g. the picking cell's keyboard/gamepad + HUD, --cell) in
  // #teleop-slot while its manual module is up: fetched with the token header, shown as a srcdoc
  // frame (same origin, so its own calls carry the token too)
  let teleopUrl = null, teleopSeq = 0;
  async function teleop(t) {
    const slot = $("teleop-slot");
    const url = t ? t.url : null;
    slot.dataset.node = t ? t.node : "";
    if (url === teleopUrl) return;
    teleopUrl = url;
    const seq = ++teleopSeq;
    slot.dataset.active = url ? "1" : "0";
    document.querySelector(".run-grid").classList.toggle("teleop-on", !!url);
    $("prompt-empty").hidden = !!url || !!(S.run && S.run.prompt);
    if (!url) { slot.innerHTML = '<span class="note">Teleoperation widget slot (none plugged in)</span>'; return; }
    slot.innerHTML = '<span class="note">loading the teleoperation widget…</span>';
    let html;
    try { html = await api(url); } catch (e) { if (seq === teleopSeq) slot.innerHTML = `<span class="note">teleop widget: ${esc(e.message)}</span>`; return; }
    if (seq !== teleopSeq) return;
    const base = url.replace(/\/$/, "");
    const boot = `<script>window.VAPLAN_CELL_BASE=${JSON.stringify(base)};window.VAPLAN_TOKEN=${JSON.stringify(TOKEN || "")};window.VAPLAN_EMBEDDED=true;<\/script>`;
    const fr = document.createElement("iframe");
    fr.id = "teleop-frame"; fr.className = "teleop-frame"; fr.title = "teleoperation widget";
    fr.srcdoc = String(html).replace(/<head>/i, "<head>" + boot);
    slot.innerHTML = `<div class="note teleop-hint">Manual module up: click the camera image to give the widget the keyboard. Keys: <span id="teleop-keys" class="teleop-keys">…</span></div>`;
    slot.appendChild(fr);
    fr.addEventListener("load", () => { try { fr.contentWindow.focus(); } catch (e) { /* ignore */ } followWidget(fr); });
  }
  // the widget's own page (same origin): its key help comes from the cell's HUD state
  // (controls.help of the subtask); shown above the frame, and the frame is as tall as its page
  function followWidget(fr) {
    let doc, win;
    try { doc = fr.contentDocument; win = fr.contentWindow; } catch (e) { return; }
    if (!doc || !doc.body) return;
    const sync = () => {
      const help = doc.getElementById("help"), keys = $("teleop-keys");
      if (keys && help) keys.textContent = help.textContent || "…";
      fr.style.height = Math.ceil(doc.body.getBoundingClientRect().height) + 2 + "px";
    };
    new win.MutationObserver(sync).observe(doc.body, { childList: true, subtree: true, characterData: true });
    new win.ResizeObserver(sync).observe(doc.body);
    sync();
  }
  function alText() {
    const s = S.run || {};
    const v = +$("al-slider").value;
    const active = s.status && s.status !== "idle";
    levelWarning();
    const ladder = S.runLevels && S.runLevels.policy === "vap+";
    if (!active) { $("al-text").innerHTML = `${ladder ? "Ladder level" : "A<sub>L</sub>"} for the next run: <b>${v}</b>`; return; }
    const pend = s.a_l_pending != null && s.a_l_pending !== s.a_l ? ` <span class="pending">→ ${s.a_l_pending} from the next subtask</span>` : "";
    const pr = (s.predicted || []).find((r) => r.level === s.a_l);
    const pred = pr ? ` <span class="pred">predicted E ${esc(fmtE(pr.expected_cost))}${pr.success_probability != null ? ", P(success) " + fmtS(pr.success_probability) : ""}</span>` : "";
    $("al-text").innerHTML = `A<sub>L</sub> <b>${s.a_l == null ? "–" : s.a_l}</b>${pend}${pred}`;
  }
  function addLog(e) {
    if (S.log.length && e.seq <= S.log[S.log.length - 1].seq) return;
    S.log.push(e);
    const ol = $("log");
    const li = document.createElement("li");
    const r = e.data && e.data.result;
    li.className = e.kind + (r === "fault" ? " fault" : "");
    const t = new Date(e.t * 1000);
    li.innerHTML = `<time>${t.toLocaleTimeString([], { hour12: false })}</time><span class="k">${esc(e.kind)}</span><span>${esc(e.text)}</span>`;
    const stick = ol.scrollTop + ol.clientHeight >= ol.scrollHeight - 4;
    ol.appendChild(li);
    while (ol.children.length > 500) ol.removeChild(ol.firstChild);
    if (S.log.length > 500) S.log.splice(0, S.log.length - 500);
    if (stick) ol.scrollTop = ol.scrollHeight;
    $("log-count").textContent = `${S.log.length} entries`;
  }
  async function runCmd(path, body) {
    msg("run-msg", "");
    try { const s = await api("/api/run/" + path, { method: "POST", json: body || {} }); applyRun(s, false); }
    catch (e) { msg("run-msg", e.message); }
  }
  // the levels the slider chooses between for the selected task (before a run: GET /api/run/levels;
  // during one: the run state's predicted levels), and one name per policy, used by the Policy
  // selector and the status alike
  const POLICY = {
    "vap": "VAP: A_L threshold (Alg. 2.1)",
    "vap+": "VAP+: ladder level (Alg. 3.1)",
    "adaptive": "Adaptive: planner proposes, you approve",
    "fixed": "Fixed plan",
  };
  const policyName = (name) => POLICY[name] || name;
  async function loadRunLevels(id) {
    let r;
    try { r = await api("/api/run/levels?task=" + encodeURIComponent(id)); } catch (e) { r = null; }
    if (id !== $("run-task").value) return;
    S.runLevels = r;
    const opt = $("run-policy-kind").querySelector("option[value='vap']");
    opt.textContent = policyName(r ? r.policy : "vap");
    $("al-scope").textContent = r && r.policy === "vap+" ? "the VAP+ ladder level; applies from the next subtask (Alg. 3.1)" : "applies from the next subtask (Alg. 2.1)";
    if (r && !(S.run && S.run.status !== "idle")) {
      const k = r.levels.length - 1, sl = $("al-slider");
      sl.max = k; $("al-max").textContent = k;
      if (+sl.value > k) sl.value = k;
    }
    alText();
  }
  // how much the chosen level costs beyond the cheapest one: a caution from CAUTION_RATIO times the
  // best level's E on, a warning from WARN_RATIO times (or a level that never finishes)
  const CAUTION_RATIO = 1.5, WARN_RATIO = 10;
  function levelWarning() {
    const s = S.run || {};
    const active = s.status && s.status !== "idle";
    const rows = active ? (s.predicted || []) : ((S.runLevels && S.runLevels.levels) || []);
    const el = $("al-warn");
    const policy = active ? s.policy : $("run-policy-kind").value;
    const chosen = active ? (s.a_l_pending != null ? s.a_l_pending : s.a_l) : +$("al-slider").value;
    const row = rows.find((r) => r.level === chosen);
    const fin = rows.filter((r) => r.expected_cost != null);
    if (policy === "adaptive" || !row || !fin.length) { el.textContent = ""; el.className = "al-warn"; delete el.dataset.level; return; }
    const bestLevel = active ? s.best_level : (S.runLevels && S.runLevels.best_level);  // the server's, as the Plan page's ★
    const best = fin.find((r) => r.level === bestLevel) || fin.reduce((a, b) => (b.expected_cost < a.expected_cost ? b : a));
    const t = S.tasks.find((x) => x.id === (active ? s.task : $("run-task").value));
    const u = t && t.units ? " " + t.units : "";
    const bestText = `the best level ${best.level} (E = ${fmt(best.expected_cost, 1)}${u})`;
    let text, tier = "";
    if (row.expected_cost == null) { text = `Level ${chosen} never finishes (E = ∞); ${bestText}.`; tier = "warn"; }
    else if (row.expected_cost <= best.expected_cost) { text = `Level ${chosen} is the cheapest level (E = ${fmt(row.expected_cost, 1)}${u}).`; }
    else {
      const ratio = row.expected_cost / best.expected_cost, extra = row.expected_cost - best.expected_cost;
      tier = ratio >= WARN_RATIO ? "warn" : ratio >= CAUTION_RATIO ? "caution" : "";
      text = `Level ${chosen} is expected to cost ${fmt(row.expected_cost, 1)}${u}: ` +
        (tier ? `${ratio.toFixed(1)}× ${bestText}` : `${(100 * (ratio - 1)).toFixed(0)} % more than ${bestText}`) +
        `, +${fmt(extra, 1)}${u} per trial.`;
    }
    el.textContent = (tier === "warn" ? "⚠ " : "") + text;
    el.className = "al-warn" + (tier ? " " + tier : "");
    el.dataset.level = String(chosen);
  }

  // ================================================================ DATA
  function dataQuery() {
    const q = new URLSearchParams();
    q.set("task", $("data-task").value || "");
    document.querySelectorAll("[data-filter]").forEach((s) => { if (s.value !== "") q.set(s.dataset.filter, s.value); });
    return q;
  }
  async function loadData() {
    S.dataLoaded = true;
    msg("data-msg", "");
    if (!S.info || !S.info.store) { msg("data-msg", "No trial store: start the console with --store S (or --demo).", "info"); return; }
    const q = dataQuery();
    const cq = new URLSearchParams(q); cq.set("by", $("cmp-by").value); cq.set("refit", $("cmp-refit").checked ? "true" : "false");
    const [tr, fit, ops, cmp] = await Promise.allSettled([api("/api/data/trials?" + q), api("/api/data/fit?" + q), api("/api/data/operators?" + q), api("/api/data/compare?" + cq)]);
    const errs = [];
    if (tr.status === "fulfilled") renderTrials(tr.value); else errs.push(tr.reason.message);
    if (fit.status === "fulfilled") renderFit(fit.value); else errs.push(fit.reason.message);
    if (ops.status === "fulfilled") renderOps(ops.value); else errs.push(ops.reason.message);
    if (cmp.status === "fulfilled") renderCompare(cmp.value); else errs.push(cmp.reason.message);
    const warns = [tr, fit, ops, cmp].filter((x) => x.status === "fulfilled").flatMap((x) => x.value.warnings || []);
    if (errs.length) msg("data-msg", [...new Set(errs)].join(" · "));
    else if (warns.length) {
      const u = [...new Set(warns)];
      msg("data-msg", u[0].slice(0, 240) + (u[0].length > 240 ? "…" : "") + (u.length > 1 ? `  (+${u.length - 1} more notes)` : ""), "info");
      $("data-msg").title = u.join("\n");
    }
  }
  function renderTrials(d) {
    for (const k of ["operator", "condition", "trial_index", "level"]) {
      const sel = $("f-" + k), cur = sel.value;
      sel.innerHTML = '<option value="">any</option>' + (d.filters[k] || []).map((v) => `<option>${esc(v)}</option>`).join("");
      sel.value = cur;
    }
    $("trials-count").textContent = `${d.total} trials, ${d.events} events${d.shown < d.total ? ", newest " + d.shown + " shown" : ""}`;
    const rows = d.trials.map((t) => `<tr><td class="l">${esc(t.trial_id)}</td><td class="l">${esc(t.operator)}</td><td class="l">${esc(t.condition)}</td><td>${t.trial_index}</td><td>${t.level == null ? "–" : t.level}</td><td>${t.events}</td><td class="l">${esc(t.result)}</td><td>${fmt(t.duration, 1)}</td><td>${fmt(t.cost, 1)}</td></tr>`);
    $("trials-table").innerHTML = '<thead><tr><th class="l">trial</th><th class="l">operator</th><th class="l">condition</th><th>#</th><th>level</th><th>events</th><th class="l">result</th><th>time</th><th>cost</th></tr></thead><tbody>' + rows.join("") + "</tbody>";
  }
  function ci(c, d) { return c ? `<span class="ci">[${fmt(c[0], d)}, ${fmt(c[1], d)}]</span>` : ""; }
  function renderFit(d) {
    const rows = d.modes.map((m) => {
      const outs = m.groups.map((g) => g.outcomes.map((o) => `${esc(o.to)}: ${fmtP(o.p)} ${ci(o.p_ci, 3)}`).join("<br>")).join("<hr>");
      return `<tr><td class="l">${esc(m.node)}</td><td class="l">${esc(m.subtask || "")}</td><td class="l">${esc(m.mode)}</td><td>${m.n}</td><td>${fmt(m.cost)} ${ci(m.cost_ci, 2)}</td><td class="l">${outs}</td><td>${m.observed ? "yes" : "<span class=ci>prior</span>"}</td></tr>`;
    });
    $("fit-table").innerHTML = '<thead><tr><th class="l">node</th><th class="l">subtask</th><th class="l">mode</th><th>n</th><th>cost [95%]</th><th class="l">outcome p [95%]</th><th>observed</th></tr></thead><tbody>' + rows.join("") + "</tbody>";
  }
  function renderOps(d) {
    const subs = d.subtasks;
    const rows = d.operators.map((o) => {
      const a = new Set(o.autonomous);
      const plan = subs.map((s) => `<span class="${a.has(s) ? "a" : "m"}" title="${esc(s)}">${a.has(s) ? "A" : "M"}</span>`).join("");
      return `<tr><td class="l">${esc(o.label)}</td><td>${o.events}</td><td>${o.optimal_level}</td><td class="l plan-str">${plan}</td><td>${fmt(o.expected_cost, 1)}</td><td>${fmt(o.manual_cost, 1)}</td><td>${fmt(o.autonomous_cost, 1)}</td></tr>`;
    });
    $("ops-table").innerHTML = `<thead><tr><th class="l">operator</th><th>events</th><th>best level</th><th class="l" title="${esc(subs.join(", "))}">plan (${esc(subs.join(" "))})</th><th>E best</th><th>E manual</th><th>E auto</th></tr></thead><tbody>` + rows.join("") + "</tbody>";
  }
  const PALETTE = ["#1f5fbf", "#c2590a", "#1b7f4c", "#7a3fc7", "#b3261e", "#0f7c8c"];
  function renderCompare(d) {
    const gs = d.groups;
    if (!gs.length) { $("cmp-table").innerHTML = '<tbody><tr><td class="l note">No trials recording a level or plan.</td></tr></tbody>'; $("cmp-plot").innerHTML = ""; return; }
    const h1 = '<tr><th class="l" rowspan="2">Autonomy level</th>' + gs.map((g) => `<th colspan="2">${esc(g.label)}</th>`).join("") + "</tr>";
    const h2 = "<tr>" + gs.map(() => "<th>Pred.</th><th>Meas.</th>").join("") + "</tr>";
    const body = d.levels.map((lv) => `<tr><td class="l">${lv}</td>` + gs.map((g) => {
      const r = g.levels.find((x) => x.level === lv);
      return r ? `<td>${fmt(r.predicted, 1)}</td><td title="n=${r.n}${r.stderr != null ? ", s.e. " + fmt(r.stderr) : ""}">${fmt(r.measured, 1)}</td>` : "<td>–</td><td>–</td>";
    }).join("") + "</tr>");
    const avg = '<tr class="avg"><td class="l">Av. Error</td>' + gs.map((g) => `<td colspan="2">${g.average_error == null ? "–" : (100 * g.average_error).toFixed(1) + "%"}</td>`).join("") + "</tr>";
    $("cmp-table").innerHTML = `<thead>${h1}${h2}</thead><tbody>${body.join("")}${avg}</tbody>`;
    // plot
    const W = 520, H = 260, L = 52, R = 130, T = 14, B = 32;
    const vals = [];
    gs.forEach((g) => g.levels.forEach((r) => { vals.push(r.predicted); vals.push(r.measured + 2 * (r.stderr || 0)); vals.push(r.measured - 2 * (r.stderr || 0)); }));
    let lo = Math.min.apply(null, vals), hi = Math.max.apply(null, vals); if (hi - lo < 1e-9) { hi += 1; lo -= 1; }
    const pad = (hi - lo) * 0.08; lo = Math.max(0, lo - pad); hi += pad;
    const l0 = Math.min.apply(null, d.levels), l1 = Math.max.apply(null, d.levels);
    const x = (l) => L + (l1 === l0 ? (W - L - R) / 2 : ((l - l0) * (W - L - R)) / (l1 - l0));
    const y = (v) => T + (H - T - B) * (1 - (v - lo) / (hi - lo));
    const o = [];
    niceTicks(lo, hi, 5).forEach((t) => o.push(`<line class="gridline" x1="${L}" x2="${W - R}" y1="${y(t)}" y2="${y(t)}"/><text x="${L - 6}" y="${y(t) + 4}" text-anchor="end">${+t.toFixed(2)}</text>`));
    o.push(`<line class="axis" x1="${L}" x2="${W - R}" y1="${H - B}" y2="${H - B}"/><line class="axis" x1="${L}" x2="${L}" y1="${T}" y2="${H - B}"/>`);
    d.levels.forEach((l) => o.push(`<text x="${x(l)}" y="${H - B + 15}" text-anchor="middle">${l}</text>`));
    o.push(`<text x="${(L + W - R) / 2}" y="${H - 3}" text-anchor="middle">autonomy level</text>`);
    gs.forEach((g, gi) => {
      const c = PALETTE[gi % PALETTE.length];
      const dx = (gi - (gs.length - 1) / 2) * 4;
      o.push(`<polyline class="pred" stroke="${c}" points="${g.levels.map((r) => x(r.level) + "," + y(r.predicted)).join(" ")}"/>`);
      g.levels.forEach((r) => {
        const e = 2 * (r.stderr || 0);
        o.push(`<line class="err" stroke="${c}" x1="${x(r.level) + dx}" x2="${x(r.level) + dx}" y1="${y(r.measured - e)}" y2="${y(r.measured + e)}"/>`);
        o.push(`<rect x="${x(r.level) + dx - 3.5}" y="${y(r.measured) - 3.5}" width="7" height="7" fill="${c}"><title>${esc(g.label)}, level ${r.level}: measured ${fmt(r.measured)} (n=${r.n}), predicted ${fmt(r.predicted)}</title></rect>`);
      });
      if (gi < 10) o.push(`<line x1="${W - R + 10}" x2="${W - R + 28}" y1="${T + 10 + gi * 18}" y2="${T + 10 + gi * 18}" stroke="${c}" stroke-width="2"/><rect x="${W - R + 16}" y="${T + 6.5 + gi * 18}" width="7" height="7" fill="${c}"/><text x="${W - R + 33}" y="${T + 14 + gi * 18}">${esc(g.label)}</text>`);
    });
    o.push(`<text x="${W - R + 10}" y="${H - B - 16}">line: predicted</text><text x="${W - R + 10}" y="${H - B - 3}">■: measured ±2 s.e.</text>`);
    $("cmp-plot").innerHTML = o.join("");
  }

  // ================================================================ boot
  async function refreshTasks() {
    const r = await api("/api/tasks");
    S.tasks = r.tasks;
    fillTaskSelect($("plan-task"));
    fillTaskSelect($("run-task"));
    fillTaskSelect($("data-task"));
  }
  async function boot() {
    window.addEventListener("hashchange", showPage);
    window.addEventListener("resize", markOverflow);
    try {
      S.info = await api("/api/info");
      await refreshTasks();
    } catch (e) { msg("plan-msg", e.message); return; }
    // plan
    $("plan-task").addEventListener("change", () => selectTask($("plan-task").value));
    $("upload").addEventListener("change", (e) => { const f = e.target.files[0]; if (f) upload(f); e.target.value = ""; });
    $("graph-level").addEventListener("change", () => selectGraphLevel(+$("graph-level").value));
    $("download").addEventListener("click", downloadPlan);
    $("param-q").addEventListener("input", searchParams);
    $("curve-log").addEventListener("change", () => { if (S.plan) renderPlan(S.plan); });
    $("whatif-reset").addEventListener("click", () => {
      S.changes = {};
      document.querySelectorAll("#whatif-list .param").forEach((row) => { const p = S.params[row.dataset.path]; row.querySelector("input").value = S.base[p.path]; row.querySelector("output").textContent = fmtVal(p, S.base[p.path]); row.classList.remove("changed"); });
      requestReplan();
    });
    $("level-table").addEventListener("click", (e) => { const td = e.target.closest("td.c"); if (td) loadWhy(+td.dataset.l, td.dataset.s); });
    // run
    $("btn-start").addEventListener("click", () => runCmd("start", { task: $("run-task").value, a_l: $("run-policy-kind").value === "adaptive" ? null : +$("al-slider").value, trials: Math.max(1, +$("run-trials").value || 1), operator: $("run-operator").value.trim(), policy: $("run-policy-kind").value }));
    $("btn-hold").addEventListener("click", () => runCmd("hold"));
    $("btn-resume").addEventListener("click", () => runCmd("resume"));
    $("btn-stop").addEventListener("click", () => runCmd("stop"));
    const sl = $("al-slider");
    sl.addEventListener("input", () => { S.draggingAL = true; alText(); });
    sl.addEventListener("change", () => { S.draggingAL = false; if (S.run && S.run.status !== "idle") runCmd("level", { a_l: +sl.value }); else alText(); });
    $("run-task").addEventListener("change", () => selectTask($("run-task").value));
    $("run-policy-kind").addEventListener("change", alText);
    const answer = (outcome) => { const p = S.run && S.run.prompt; if (!p) return; runCmd("answer", { prompt: p.id, outcome: outcome, successor: $("prompt-successor").value, reason: $("fault-reason").value }); $("fault-reason").value = ""; };
    $("btn-success").addEventListener("click", () => answer("success"));
    $("btn-retry").addEventListener("click", () => answer("retry"));
    $("btn-fault").addEventListener("click", () => answer("fault"));
    const decide = (approve) => { const pr = S.run && S.run.proposal; if (pr) runCmd("proposal", { proposal: pr.id, approve: approve }); };
    $("btn-approve").addEventListener("click", () => decide(true));
    $("btn-decline").addEventListener("click", () => decide(false));
    // data
    $("data-refresh").addEventListener("click", loadData);
    $("data-task").addEventListener("change", () => selectTask($("data-task").value));
    $("cmp-by").addEventListener("change", loadData);
    $("cmp-refit").addEventListener("change", loadData);
    // initial
    const kept = sessionStorage.getItem("vaplan-task");
    const first = S.tasks.find((t) => t.id === kept) || S.tasks[0];
    if (first) await selectTask(first.id);
    showPage();
    connect();
    document.body.dataset.ready = "1";
  }

  // public hooks: teleoperation widgets and tests
  window.vaplan = {
    state: S,
    answer: (outcome, successor, reason) => { const p = S.run && S.run.prompt; if (p) return runCmd("answer", { prompt: p.id, outcome: outcome, successor: successor, reason: reason }); },
    teleopSlot: () => $("teleop-slot"),
    proposal: (approve) => { const pr = S.run && S.run.proposal; if (pr) return runCmd("proposal", { proposal: pr.id, approve: !!approve }); },
    timings: () => S.timings.slice(),
  };
  boot();
})();
