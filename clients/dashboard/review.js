// rinknav review: every lap of a recorded session, in pictures. Plain JS, no build step.
// Served by rinknavd at /review (the sessions from /api/sessions, a review from
// /api/sessions/NAME/review), or inlined by `rinknav-analyze --html` with the review as data in
// #review-data (then no network at all). The review's JSON is protocol/README.md "Review".
'use strict';

const state = {
  review: null, session: null, canDelete: false, embedded: false,
  plots: [],            // every uPlot, for resizing and printing
  laps: [],             // [{ skater, lap, index }] of laps with a profile, for the comparison
  a: null, b: null,     // indices into laps
  diffSpeed: null, diffTime: null,
};
const token = new URLSearchParams(location.search).get('token');
const $ = (sel, root) => (root || document).querySelector(sel);

// ---- helpers --------------------------------------------------------------------------------
function api(path, options) {
  const headers = token ? { Authorization: 'Bearer ' + token } : {};
  return fetch(path, Object.assign({ headers, cache: 'no-store' }, options || {}));
}
function setStatus(text) { $('#status').textContent = text; }
// The daemon's errors are {"error": "..."}: the sentence, not the JSON.
async function errorText(res) {
  const text = (await res.text()).trim();
  try { return JSON.parse(text).error || text; } catch { return text || res.statusText; }
}
const kmh = (mps) => (mps * 3.6).toFixed(1);
const secs = (s) => s.toFixed(2);
function duration(s) {
  const h = Math.floor(s / 3600), m = Math.floor((s % 3600) / 60), r = Math.floor(s % 60);
  return (h ? h + ' h ' : '') + m + ' min ' + String(r).padStart(2, '0') + ' s';
}
function megabytes(bytes) { return (bytes / 1e6).toFixed(bytes < 1e7 ? 1 : 0) + ' MB'; }
function download(name, blob) {
  const a = document.createElement('a');
  a.href = URL.createObjectURL(blob); a.download = name;
  document.body.appendChild(a); a.click(); a.remove();
}
function fileStem() { return 'rinknav-' + (state.review ? state.review.file.replace(/\.jsonl.*$/, '') : 'review'); }

// Laps first (light) to last (dark): a sequential ramp, so "later" reads as "darker".
function lapColor(i, n) {
  const t = n <= 1 ? 1 : i / (n - 1);
  return `hsl(${205 - 40 * t}, ${55 + 30 * t}%, ${72 - 47 * t}%)`;
}

// ---- the list of sessions ---------------------------------------------------------------------
async function showList() {
  $('#review-panel').hidden = true;
  $('#sessions-panel').hidden = false;
  setStatus('reading the sessions…');
  let list;
  try {
    const res = await api('/api/sessions');
    if (!res.ok) throw new Error(await errorText(res));
    list = await res.json();
  } catch (e) { setStatus('cannot list the sessions: ' + e.message); return; }
  state.canDelete = list.can_delete;
  const body = $('#sessions tbody');
  body.textContent = '';
  for (const s of list.sessions) {
    const tr = document.createElement('tr');
    tr.dataset.session = s.name;
    const start = new Date(s.start_t * 1000);
    const cells = [start.toLocaleDateString(), start.toLocaleTimeString([], { hour12: false }), duration(s.duration_s),
      s.skaters ? s.skaters.join(', ') || 'none' : '–', s.laps === null ? '–' : String(s.laps), megabytes(s.bytes)];
    for (const text of cells) { const td = document.createElement('td'); td.textContent = text; tr.appendChild(td); }
    if (s.recording) tr.cells[0].textContent += ' (recording)';
    const td = document.createElement('td');
    const open = document.createElement('a');
    open.href = '#session=' + encodeURIComponent(s.name); open.textContent = 'Open'; open.className = 'open';
    td.appendChild(open);
    if (state.canDelete && !s.recording) {
      const del = document.createElement('button');
      del.type = 'button'; del.textContent = 'Delete'; del.className = 'delete';
      del.addEventListener('click', () => deleteSession(s.name));
      td.appendChild(del);
    }
    tr.appendChild(td);
    body.appendChild(tr);
  }
  setStatus(list.sessions.length ? `${list.sessions.length} sessions` : 'no sessions recorded yet');
}

async function deleteSession(name) {
  if (!confirm(`Delete ${name} and its review? The raw recording cannot be recovered.`)) return;
  const res = await api('/api/sessions/' + encodeURIComponent(name), { method: 'DELETE' });
  setStatus(res.ok ? `${name} deleted` : `not deleted: ${await errorText(res)}`);
  if (res.ok) showList();
}

// ---- one session ------------------------------------------------------------------------------
async function openSession(name) {
  $('#sessions-panel').hidden = true;
  $('#review-panel').hidden = true;  // not the last session's figures under this one's name
  setStatus(`reviewing ${name}… (a long session takes a while the first time)`);
  try {
    const res = await api('/api/sessions/' + encodeURIComponent(name) + '/review');
    if (!res.ok) throw new Error(await errorText(res));
    showReview(await res.json());
  } catch (e) { setStatus(`cannot review ${name}: ${e.message}`); }
}

function showReview(review) {
  state.review = review;
  for (const u of state.plots) u.destroy();
  state.plots = [];
  $('#review-panel').hidden = false;
  const start = new Date(review.start_t * 1000);
  $('#review-title').textContent = `${review.rink.name}, ${start.toLocaleDateString()} ${start.toLocaleTimeString([], { hour12: false })}`;
  const laps = review.skaters.reduce((n, s) => n + s.laps.length, 0);
  $('#review-summary').textContent = `${duration(review.duration_s)}, ${review.skaters.length} skaters, ${laps} laps, ` +
    `lap ${review.lap_m.toFixed(1)} m (finish line at loop ${review.loops[0] ? review.loops[0].name : '–'}), ${review.file}` +
    (review.bad_lines ? `, ${review.bad_lines} unreadable lines skipped` : '');
  state.laps = [];
  review.skaters.forEach((s, si) => s.laps.forEach((l, li) => { if (l.profile) state.laps.push({ skater: si, lap: li }); }));
  const holder = $('#skaters');
  holder.textContent = '';
  review.skaters.forEach((s, si) => holder.appendChild(skaterCard(s, si)));
  setupComparison();
  setStatus(state.laps.length ? '' : 'no complete lap in this session');
}

function lapOf(k) { const p = state.laps[k]; const s = state.review.skaters[p.skater]; return { s, l: s.laps[p.lap] }; }
function lapLabel(k) { const { s, l } = lapOf(k); return `${s.name} — lap ${l.lap} (${secs(l.lap_time_s)} s${l.best ? ', best' : ''})`; }

// ---- plots -----------------------------------------------------------------------------------
// Straights and curves (curves shaded) and the loops (dashed, named) on the station axis.
function drawTrackMarks(u) {
  const r = state.review, g = u.ctx, { top, height } = u.bbox;
  g.save();
  g.fillStyle = 'rgba(120, 150, 180, 0.13)';
  for (const seg of r.segments) {
    if (seg.kind !== 'curve') continue;
    const x0 = u.valToPos(seg.from_m, 'x', true), x1 = u.valToPos(seg.to_m, 'x', true);
    g.fillRect(x0, top, x1 - x0, height);
  }
  g.strokeStyle = '#50708d'; g.fillStyle = '#2b3a48'; g.lineWidth = 1 * devicePixelRatio;
  g.setLineDash([4 * devicePixelRatio, 4 * devicePixelRatio]);
  g.font = `${11 * devicePixelRatio}px system-ui, sans-serif`; g.textAlign = 'left'; g.textBaseline = 'top';
  for (const loop of r.loops) {
    const x = u.valToPos(loop.at_m, 'x', true);
    g.beginPath(); g.moveTo(x, top); g.lineTo(x, top + height); g.stroke();
    g.fillText(loop.name, x + 3 * devicePixelRatio, top + 2 * devicePixelRatio);
  }
  g.restore();
}
function drawZero(u) {
  const y = u.valToPos(0, 'y', true), g = u.ctx;
  g.save(); g.strokeStyle = '#16202a'; g.lineWidth = devicePixelRatio;
  g.beginPath(); g.moveTo(u.bbox.left, y); g.lineTo(u.bbox.left + u.bbox.width, y); g.stroke(); g.restore();
}

function plotWidth(el) { return Math.max(280, Math.floor((el.clientWidth || el.parentElement.clientWidth || 600) - 4)); }

function makePlot(el, series, data, yLabel, extra) {
  const opts = Object.assign({
    width: plotWidth(el), height: 250,
    scales: { x: { time: false, range: [0, state.review.lap_m] } },
    axes: [{ label: 'metres after the finish line' }, { label: yLabel }],
    legend: { show: false },
    cursor: { drag: { x: false, y: false } },
    series: [{ label: 'm' }, ...series],
    hooks: { drawClear: [drawTrackMarks] },
  }, extra || {});
  const u = new uPlot(opts, data, el);
  // A tablet has no hover: a touch moves the cursor.
  const touch = (e) => {
    const r = u.over.getBoundingClientRect(), t = e.touches[0];
    u.setCursor({ left: t.clientX - r.left, top: t.clientY - r.top });
    e.preventDefault();
  };
  u.over.addEventListener('touchstart', touch, { passive: false });
  u.over.addEventListener('touchmove', touch, { passive: false });
  el.uplot = u;
  state.plots.push(u);
  return u;
}

function savePng(u, name) {
  const src = u.ctx.canvas, out = document.createElement('canvas');
  out.width = src.width; out.height = src.height;
  const g = out.getContext('2d');
  g.fillStyle = '#fff'; g.fillRect(0, 0, out.width, out.height); g.drawImage(src, 0, 0);
  out.toBlob((blob) => download(`${fileStem()}-${name}.png`, blob), 'image/png');
}
function saveCanvasPng(canvas, name) {
  const out = document.createElement('canvas');
  out.width = canvas.width; out.height = canvas.height;
  const g = out.getContext('2d');
  g.fillStyle = '#e8f1f8'; g.fillRect(0, 0, out.width, out.height); g.drawImage(canvas, 0, 0);
  out.toBlob((blob) => download(`${fileStem()}-${name}.png`, blob), 'image/png');
}

// A lap on the rink, coloured by speed between lo and hi (m/s).
function drawLapMap(canvas, lap, lo, hi) {
  const r = state.review, g = canvas.getContext('2d'), v = Rink.view(r.rink, canvas);
  g.clearRect(0, 0, canvas.width, canvas.height);
  Rink.drawBackground(g, r.rink, r.loops, v);
  if (!lap || !lap.profile) return;
  Rink.drawSpeedTrace(g, v, lap.x_m.map((x, i) => [x, lap.y_m[i], lap.speed_mps[i]]), lo, hi, 5);
  // Where the fastest and slowest 50 m are, named beside the track.
  g.font = 'bold 12px system-ui, sans-serif'; g.fillStyle = '#16202a'; g.textAlign = 'center';
  for (const [what, st] of [['fastest 50 m', lap.fastest_50m], ['slowest 50 m', lap.slowest_50m]]) {
    const s = r.finish_s_m + (st.from_m + st.to_m) / 2;
    g.fillText(what, ...v.toPx(...Rink.at(r.rink, s, -6)));  // in the infield, never off the canvas
  }
}
function speedRange(laps) {
  const all = laps.flatMap((l) => (l && l.profile ? l.speed_mps : []));
  return all.length ? [Math.min(...all), Math.max(...all)] : [0, 1];
}
function mapCaption(s, l) {
  if (!l) return '';
  const [lo, hi] = speedRange([l]);
  return `${s.name}, lap ${l.lap}: ${secs(l.lap_time_s)} s (${kmh(state.review.lap_m / l.lap_time_s)} km/h), ` +
    `${kmh(lo)}–${kmh(hi)} km/h`;
}

// ---- one skater ------------------------------------------------------------------------------
function lapRows(s) {
  const r = state.review, profiled = s.laps.find((l) => l.profile);
  const splits = profiled ? profiled.splits_100m.map((x) => `${x.from_m.toFixed(0)}–${x.to_m.toFixed(0)} m`) : [];
  const curves = profiled ? profiled.curves.map((c, i) => `Curve ${i + 1} in → out (km/h)`) : [];
  const head = ['Lap', 'Time (s)', 'km/h', ...splits.map((x) => x + ' (s)'), ...curves, 'Fastest 50 m (s, from)',
    'Slowest 50 m (s, from)', 'Strokes/s straights', 'Strokes/s curves'];
  const rows = s.laps.map((l) => {
    const cells = [String(l.lap), l.lap_time_s.toFixed(3), kmh(r.lap_m / l.lap_time_s)];
    const stretchText = (st) => `${secs(st.time_s)} @ ${st.from_m.toFixed(0)} m`;
    if (!l.profile) return cells.concat(Array(head.length - 3).fill('–'));
    return cells.concat(l.splits_100m.map((x) => secs(x.time_s)), l.curves.map((c) => `${kmh(c.entry_mps)} → ${kmh(c.exit_mps)}`),
      [stretchText(l.fastest_50m), stretchText(l.slowest_50m),
       l.stroke_rate_straights_hz === null ? '–' : l.stroke_rate_straights_hz.toFixed(2),
       l.stroke_rate_curves_hz === null ? '–' : l.stroke_rate_curves_hz.toFixed(2)]);
  });
  return { head, rows };
}

function lapsCsv(s) {
  const q = (x) => '"' + String(x).replace(/"/g, '""') + '"';
  const profiled = s.laps.find((l) => l.profile);
  const nSplits = profiled ? profiled.splits_100m.length : 0, nCurves = profiled ? profiled.curves.length : 0;
  const head = ['skater_id', 'skater', 'lap', 'lap_time_s', 'best', 'start_utc', ...profiledNames(profiled),
    'fastest_50m_from_m', 'fastest_50m_s', 'slowest_50m_from_m', 'slowest_50m_s', 'stroke_rate_straights_hz', 'stroke_rate_curves_hz'];
  const lines = [head.join(',')];
  for (const l of s.laps) {
    const row = [q(s.id), q(s.name), l.lap, l.lap_time_s.toFixed(3), l.best ? 1 : 0, new Date(l.start_t * 1000).toISOString()];
    if (l.profile) {
      row.push(...l.splits_100m.map((x) => x.time_s.toFixed(3)), ...l.curves.flatMap((c) => [c.entry_mps.toFixed(3), c.exit_mps.toFixed(3)]),
        l.fastest_50m.from_m, l.fastest_50m.time_s.toFixed(3), l.slowest_50m.from_m, l.slowest_50m.time_s.toFixed(3),
        l.stroke_rate_straights_hz ?? '', l.stroke_rate_curves_hz ?? '');
    } else {
      row.push(...Array(nSplits + 2 * nCurves + 6).fill(''));
    }
    lines.push(row.join(','));
  }
  return lines.join('\n') + '\n';
  function profiledNames(p) {
    if (!p) return [];
    return [...p.splits_100m.map((x) => `split_${x.from_m.toFixed(0)}_${x.to_m.toFixed(0)}_m_s`),
      ...p.curves.flatMap((c, i) => [`curve${i + 1}_entry_mps`, `curve${i + 1}_exit_mps`])];
  }
}

function skaterCard(s, si) {
  const card = $('#skater-template').content.firstElementChild.cloneNode(true);
  card.dataset.skater = s.id;
  $('.skater-name', card).textContent = s.name;
  const best = s.laps.find((l) => l.best);
  $('.skater-summary', card).textContent = `${s.phone ? 'phone and loops' : 'loops only (no phone)'}, ${s.passings} passings, ` +
    `${s.laps.length} laps` + (best ? `, best lap ${best.lap}: ${best.lap_time_s.toFixed(3)} s` : '');
  // Rows and the overlay after the card is in the page (it sizes the plot).
  requestAnimationFrame(() => fillSkater(card, s, si));
  return card;
}

function fillSkater(card, s, si) {
  const r = state.review;
  const { head, rows } = lapRows(s);
  const thead = $('table.laps thead', card), tbody = $('table.laps tbody', card);
  const htr = document.createElement('tr');
  for (const h of head) { const th = document.createElement('th'); th.scope = 'col'; th.textContent = h; htr.appendChild(th); }
  thead.appendChild(htr);
  rows.forEach((cells, li) => {
    const tr = document.createElement('tr');
    if (s.laps[li].best) tr.classList.add('best');
    tr.dataset.lap = s.laps[li].lap;
    for (const c of cells) { const td = document.createElement('td'); td.textContent = c; tr.appendChild(td); }
    tr.addEventListener('click', (e) => {
      const k = state.laps.findIndex((p) => p.skater === si && p.lap === li);
      if (k < 0) return;
      pick(e.shiftKey ? 'b' : 'a', k);
    });
    tbody.appendChild(tr);
  });
  $('button.csv', card).addEventListener('click', () =>
    download(`${fileStem()}-${s.id}-laps.csv`, new Blob([lapsCsv(s)], { type: 'text/csv' })));
  const profiled = s.laps.filter((l) => l.profile);
  const bestLap = s.laps.find((l) => l.best && l.profile) || profiled[0];
  const [lo, hi] = speedRange([bestLap]);
  drawLapMap($('canvas.best-map', card), bestLap, lo, hi);
  $('.best-caption', card).textContent = bestLap ? 'Best lap on the rink, blue slow → red fast: ' + mapCaption(s, bestLap) : 'No complete lap.';
  $('button.map-png', card).addEventListener('click', () => saveCanvasPng($('canvas.best-map', card), `${s.id}-best-lap`));
  if (!profiled.length) { $('.plot.overlay', card).textContent = 'No lap the smoothed track covers whole.'; return; }
  const el = $('.plot.overlay', card), readout = $('.overlay-readout', card);
  const series = profiled.map((l, i) => ({ label: 'lap ' + l.lap, stroke: lapColor(i, profiled.length), width: l.best ? 3.5 : 1.5 }));
  const data = [r.grid_m, ...profiled.map((l) => l.speed_mps.map((v) => v * 3.6))];
  const u = makePlot(el, series, data, 'km/h', {
    // At least 10 km/h tall: a steady lap must not look like a roller coaster.
    scales: { x: { time: false, range: [0, r.lap_m] }, y: { range: (u, lo, hi) => {
      const mid = (lo + hi) / 2, half = Math.max(5, (hi - lo) / 2 + 1);
      return [Math.max(0, Math.floor(mid - half)), Math.ceil(mid + half)];
    } } },
    hooks: {
      drawClear: [drawTrackMarks],
      setCursor: [(u) => {
        const i = u.cursor.idx;
        if (i === null || i === undefined || u.cursor.top < 0) { readout.innerHTML = '&nbsp;'; return; }
        // The lap nearest the pointer at this station.
        const want = u.posToVal(u.cursor.top, 'y');
        let k = 0;
        for (let j = 1; j < profiled.length; ++j) if (Math.abs(data[j + 1][i] - want) < Math.abs(data[k + 1][i] - want)) k = j;
        const l = profiled[k], sr = l.stroke_rate_hz[i];
        readout.textContent = `lap ${l.lap} · ${r.grid_m[i].toFixed(0)} m · ${kmh(l.speed_mps[i])} km/h · ` +
          `${sr === null ? '–' : sr.toFixed(2)} strokes/s · ${l.elapsed_s[i].toFixed(2)} s into the lap`;
      }],
    },
  });
  $('.plot-head button.png', card).addEventListener('click', () => savePng(u, `${s.id}-laps`));
}

// ---- the comparison --------------------------------------------------------------------------
function setupComparison() {
  const panel = $('#compare-panel');
  panel.hidden = state.laps.length < 2;
  if (state.laps.length < 2) return;
  for (const id of ['#compare-a', '#compare-b']) {
    const sel = $(id);
    sel.textContent = '';
    state.laps.forEach((_, k) => { const o = document.createElement('option'); o.value = k; o.textContent = lapLabel(k); sel.appendChild(o); });
    sel.onchange = () => pick(id === '#compare-a' ? 'a' : 'b', Number(sel.value));
  }
  // A: the first skater's best lap; B: the second skater's best, else her own lap before it.
  const bestOf = (si) => state.laps.findIndex((p) => p.skater === si && state.review.skaters[si].laps[p.lap].best);
  let a = bestOf(state.laps[0].skater);
  if (a < 0) a = 0;
  const other = state.laps.find((p) => p.skater !== state.laps[a].skater);
  let b = other ? bestOf(other.skater) : -1;
  if (b < 0) b = other ? state.laps.indexOf(other) : (a > 0 ? a - 1 : a + 1);
  state.a = a; state.b = b;
  const mk = (el, label, color) => makePlot(el, [{ label, stroke: color, width: 2, fill: color + '22' }],
    [state.review.grid_m, state.review.grid_m.map(() => null)], label, { hooks: { drawClear: [drawTrackMarks, drawZero], setCursor: [compareReadout] } });
  $('#plot-diff-speed').textContent = ''; $('#plot-diff-time').textContent = '';
  state.diffSpeed = mk($('#plot-diff-speed'), 'km/h', '#1971c2');
  state.diffTime = mk($('#plot-diff-time'), 's', '#d9480f');
  for (const btn of document.querySelectorAll('#compare-panel button.png[data-plot]'))
    btn.onclick = () => savePng(btn.dataset.plot === 'diff-speed' ? state.diffSpeed : state.diffTime, 'compare-' + btn.dataset.plot);
  for (const btn of document.querySelectorAll('#compare-panel button.png[data-map]'))
    btn.onclick = () => saveCanvasPng($('#' + btn.dataset.map), btn.dataset.map === 'map-a' ? 'lap-a' : 'lap-b');
  updateComparison();
}

function pick(which, k) {
  state[which] = k;
  $('#compare-' + which).value = k;
  updateComparison();
  $('#compare-panel').scrollIntoView({ behavior: 'smooth', block: 'start' });
}

function updateComparison() {
  if (state.a === null || state.b === null || !state.diffSpeed) return;
  const A = lapOf(state.a), B = lapOf(state.b);
  $('#compare-a').value = state.a; $('#compare-b').value = state.b;
  const grid = state.review.grid_m;
  state.diffSpeed.setData([grid, grid.map((_, i) => (A.l.speed_mps[i] - B.l.speed_mps[i]) * 3.6)]);
  state.diffTime.setData([grid, grid.map((_, i) => A.l.elapsed_s[i] - B.l.elapsed_s[i])]);
  const [lo, hi] = speedRange([A.l, B.l]);
  drawLapMap($('#map-a'), A.l, lo, hi);
  drawLapMap($('#map-b'), B.l, lo, hi);
  $('#map-a-caption').textContent = 'A: ' + mapCaption(A.s, A.l);
  $('#map-b-caption').textContent = 'B: ' + mapCaption(B.s, B.l);
  for (const tr of document.querySelectorAll('table.laps tr')) tr.classList.remove('picked-a', 'picked-b');
  for (const [which, P] of [['a', A], ['b', B]]) {
    const tr = document.querySelector(`.skater[data-skater="${CSS.escape(P.s.id)}"] table.laps tr[data-lap="${P.l.lap}"]`);
    if (tr) tr.classList.add('picked-' + which);
  }
  const end = A.l.elapsed_s[grid.length - 1] - B.l.elapsed_s[grid.length - 1];
  $('#compare-readout').textContent = `At the finish A is ${Math.abs(end).toFixed(2)} s ${end <= 0 ? 'ahead of' : 'behind'} B ` +
    `(lap times ${A.l.lap_time_s.toFixed(3)} and ${B.l.lap_time_s.toFixed(3)} s, from the decoder).`;
}

function compareReadout(u) {
  const i = u.cursor.idx;
  if (i === null || i === undefined || state.a === null) return;
  const A = lapOf(state.a).l, B = lapOf(state.b).l, m = state.review.grid_m[i];
  const dt = A.elapsed_s[i] - B.elapsed_s[i];
  $('#compare-readout').textContent = `${m.toFixed(0)} m: A ${kmh(A.speed_mps[i])} km/h, B ${kmh(B.speed_mps[i])} km/h ` +
    `(A − B ${((A.speed_mps[i] - B.speed_mps[i]) * 3.6).toFixed(1)} km/h); A ${Math.abs(dt).toFixed(2)} s ${dt <= 0 ? 'ahead' : 'behind'}`;
}

// ---- sizing and printing -----------------------------------------------------------------------
function resizePlots(widthFor) {
  for (const u of state.plots) u.setSize({ width: widthFor(u), height: 250 });
}
window.addEventListener('resize', () => resizePlots((u) => plotWidth(u.root.parentElement)));
// One A4 page is about 700 CSS px wide at the printer's 96 dpi.
window.addEventListener('beforeprint', () => resizePlots(() => 700));
window.addEventListener('afterprint', () => resizePlots((u) => plotWidth(u.root.parentElement)));
$('#print').addEventListener('click', () => window.print());

// ---- routing ---------------------------------------------------------------------------------
function route() {
  if (state.embedded) return;
  const m = location.hash.match(/^#session=(.+)$/);
  if (m) openSession(decodeURIComponent(m[1])); else showList();
}

const embedded = document.getElementById('review-data');
if (embedded) {  // a report written by rinknav-analyze --html: the data is in the page
  state.embedded = true;
  $('header nav').hidden = true;
  showReview(JSON.parse(embedded.textContent));
} else {
  if (token) $('#to-live').href = '/?token=' + encodeURIComponent(token);
  $('#to-list').addEventListener('click', (e) => { e.preventDefault(); location.hash = ''; showList(); });
  window.addEventListener('hashchange', route);
  route();
}
