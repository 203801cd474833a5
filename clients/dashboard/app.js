// rinknav coach dashboard: plain JS, no build step. Everything it shows comes from the
// WebSocket messages documented in protocol/README.md (hello, estimate, passing, lap, split,
// status). Names, speeds, laps and tables are text in the page; the rink is a canvas.
'use strict';

const COLORS = ['#d9480f', '#1971c2', '#2f9e44', '#9c36b5', '#e8590c', '#0c8599', '#c2255c', '#5f3dc4'];
const TRAIL_S = 4, CHART_S = 60, RENDER_DELAY_MS = 150, LABEL_LINE_PX = 15;

// `/?skater=ID`: one skater's big numbers, for a phone handed to her (the rest hidden).
const soloId = new URLSearchParams(location.search).get('skater');

const state = {
  rink: null, loops: [], skaters: new Map(), order: [], selected: null,
  splits: [], clockOffsetMs: null, ws: null, chart: null, histories: 0,
};

function skater(id, name) {
  if (!state.skaters.has(id)) {
    const k = state.order.length;
    const sk = { id, name: name || id, color: COLORS[k % COLORS.length], est: [], trail: [], lapTrace: [], speeds: [],
                 lap: 0, lastLap: null, row: null, traceLap: null };
    state.skaters.set(id, sk);
    state.order.push(id);
    addRow(sk);
    rebuildChart();
  } else if (name) {
    const sk = state.skaters.get(id);
    sk.name = name;
    sk.row.cells[0].lastChild.textContent = name;
  }
  return state.skaters.get(id);
}

// ---- rink (geometry and drawing in rink.js) --------------------------------------------------
let rinkBackground = null;
function drawRinkBackground(canvas) {
  const off = document.createElement('canvas');
  off.width = canvas.width; off.height = canvas.height;
  Rink.drawBackground(off.getContext('2d'), state.rink, state.loops, Rink.view(state.rink, canvas));
  rinkBackground = off;
}

function interpolated(sk, nowServerMs) {
  const e = sk.est;
  if (!e.length) return null;
  if (e.length === 1 || nowServerMs >= e[e.length - 1].t * 1000) return e[e.length - 1];
  for (let i = e.length - 1; i > 0; --i) {
    const a = e[i - 1], b = e[i];
    if (a.t * 1000 <= nowServerMs) {
      const f = Math.min(1, (nowServerMs - a.t * 1000) / Math.max(1, (b.t - a.t) * 1000));
      return { x: a.x + f * (b.x - a.x), y: a.y + f * (b.y - a.y) };
    }
  }
  return e[0];
}

function render() {
  const canvas = document.getElementById('rink');
  const g = canvas.getContext('2d');
  g.clearRect(0, 0, canvas.width, canvas.height);
  if (state.rink) {
    if (!rinkBackground) drawRinkBackground(canvas);
    g.drawImage(rinkBackground, 0, 0);
    const v = Rink.view(state.rink, canvas);
    const nowServerMs = state.clockOffsetMs === null ? 0 : Date.now() - state.clockOffsetMs - RENDER_DELAY_MS;
    const sel = state.selected ? state.skaters.get(state.selected) : null;
    if (sel && sel.lapTrace.length > 1) {  // the current lap coloured by speed
      const speeds = sel.lapTrace.map(p => p.speed);
      Rink.drawSpeedTrace(g, v, sel.lapTrace.map(p => [p.x, p.y, p.speed]), Math.min(...speeds), Math.max(...speeds));
    }
    const labels = [];  // placed name boxes: a name that would cover another is stacked below it
    g.font = 'bold 13px system-ui, sans-serif'; g.textAlign = 'left';
    for (const id of state.order) {
      const sk = state.skaters.get(id);
      const p = interpolated(sk, nowServerMs);
      if (!p) continue;
      g.strokeStyle = sk.color; g.globalAlpha = 0.5; g.lineWidth = 2; g.beginPath();
      sk.trail.forEach((q, i) => { const [x, y] = v.toPx(q.x, q.y); i ? g.lineTo(x, y) : g.moveTo(x, y); });
      g.stroke(); g.globalAlpha = 1;
      const [x, y] = v.toPx(p.x, p.y);
      g.fillStyle = sk.color; g.beginPath(); g.arc(x, y, id === state.selected ? 8 : 6, 0, 2 * Math.PI); g.fill();
      const box = { x: x + 9, y: y - 8, w: g.measureText(sk.name).width, h: LABEL_LINE_PX };
      while (labels.some((b) => box.x < b.x + b.w && b.x < box.x + box.w && box.y - box.h < b.y && b.y - b.h < box.y)) box.y += LABEL_LINE_PX;
      labels.push(box);
      if (box.y !== y - 8) {  // moved: a thin line from the dot to its name
        g.strokeStyle = sk.color; g.lineWidth = 1; g.beginPath(); g.moveTo(x, y); g.lineTo(box.x, box.y - 4); g.stroke();
      }
      g.fillStyle = '#111'; g.fillText(sk.name, box.x, box.y);
      sk.labelBox = box;
    }
  }
  requestAnimationFrame(render);
}

// ---- one skater, big (/?skater=ID) ------------------------------------------------------------
function renderSolo(estimate) {
  if (!soloId) return;
  const sk = state.skaters.get(soloId);
  const known = !!sk;
  document.getElementById('solo-name').textContent = known ? sk.name : `no skater "${soloId}" at this rink`;
  if (!known) return;
  if (estimate) {
    document.getElementById('solo-kmh').textContent = (estimate.speed * 3.6).toFixed(1);
    document.getElementById('solo-lap').textContent = estimate.lap;
  }
  document.getElementById('solo-laptime').textContent = sk.lastLap === null ? '–' : sk.lastLap.toFixed(2);
  const split = state.splits.filter((r) => r.skater === soloId).at(-1);
  document.getElementById('solo-split').textContent = split ? `${split.time.toFixed(2)} s` : '–';
  document.getElementById('solo-split-where').textContent = split ? `${split.from} → ${split.to}` : '';
}

// ---- tables -------------------------------------------------------------------------------
function addRow(sk) {
  const tr = document.createElement('tr');
  tr.id = 'skater-' + sk.id;
  tr.dataset.skater = sk.id;
  tr.innerHTML = '<td><span class="swatch"></span><span class="name"></span></td><td class="kmh">–</td><td class="mps">–</td>' +
    '<td class="lap">0</td><td class="lastlap">–</td><td class="dist">–</td><td class="strokes">–</td><td class="src">–</td><td class="sig">–</td>';
  tr.querySelector('.swatch').style.background = sk.color;
  tr.querySelector('.name').textContent = sk.name;
  tr.addEventListener('click', () => select(state.selected === sk.id ? null : sk.id));
  document.querySelector('#skaters tbody').appendChild(tr);
  sk.row = tr;
}

function select(id) {
  state.selected = id;
  for (const sk of state.skaters.values()) sk.row.classList.toggle('selected', sk.id === id);
  const label = id ? state.skaters.get(id).name : 'all skaters';
  document.getElementById('chart-skater').textContent = label;
  document.getElementById('table-skater').textContent = label;
  renderSplits();
  rebuildChart();
}

function fmtTime(t) { return new Date(t * 1000).toLocaleTimeString([], { hour12: false }); }

function renderSplits() {
  if (state.loadingHistory) return;  // once, after the history's events
  const body = document.querySelector('#splits tbody');
  body.textContent = '';
  const rows = state.splits.filter(r => !state.selected || r.skater === state.selected).slice(-200).reverse();
  for (const r of rows) {
    const tr = document.createElement('tr');
    tr.className = 'split-row kind-' + r.kind.replace(/\W+/g, '');
    for (const text of [fmtTime(r.t), state.skaters.get(r.skater)?.name || r.skater, r.kind, r.from, r.to, r.time.toFixed(3)]) {
      const td = document.createElement('td'); td.textContent = text; tr.appendChild(td);
    }
    body.appendChild(tr);
  }
}

function exportCsv() {
  const q = (s) => '"' + String(s).replace(/"/g, '""') + '"';
  const lines = ['utc_time,skater_id,skater,kind,from,to,time_s'];
  for (const r of state.splits.filter(r => !state.selected || r.skater === state.selected))
    lines.push([new Date(r.t * 1000).toISOString(), q(r.skater), q(state.skaters.get(r.skater)?.name || r.skater), r.kind, q(r.from), q(r.to), r.time.toFixed(3)].join(','));
  const blob = new Blob([lines.join('\n') + '\n'], { type: 'text/csv' });
  const a = document.createElement('a');
  a.href = URL.createObjectURL(blob);
  a.download = 'rinknav-laps-' + new Date().toISOString().slice(0, 19).replace(/[:T]/g, '-') + '.csv';
  document.body.appendChild(a); a.click(); a.remove();
}

// ---- chart (uPlot, vendored) ---------------------------------------------------------------
function rebuildChart() {
  const el = document.getElementById('chart');
  if (typeof uPlot === 'undefined') return;
  if (state.chart) { state.chart.destroy(); state.chart = null; }
  const ids = state.order.filter(id => !state.selected || id === state.selected);
  const opts = {
    width: Math.max(300, (el.clientWidth || 600) - 10), height: 220,
    scales: { x: { time: true }, y: { range: (u, lo, hi) => [0, Math.max(50, Math.ceil(hi / 5) * 5)] } },
    axes: [{}, { label: 'km/h' }],
    series: [{}, ...ids.map(id => ({ label: state.skaters.get(id).name, stroke: state.skaters.get(id).color, width: 2 }))],
  };
  state.chart = new uPlot(opts, chartData(ids), el);
  state.chartIds = ids;
}

function chartData(ids) {
  // One time axis at 4 Hz over the last 60 s; each skater's speed at those times.
  const now = state.clockOffsetMs === null ? Date.now() / 1000 : (Date.now() - state.clockOffsetMs) / 1000;
  const xs = [];
  for (let t = Math.floor((now - CHART_S) * 4) / 4; t <= now; t += 0.25) xs.push(t);
  const series = ids.map(id => {
    const sp = state.skaters.get(id).speeds;
    let j = 0;
    return xs.map(t => {
      while (j + 1 < sp.length && sp[j + 1][0] <= t) ++j;
      return sp.length && sp[j][0] <= t && t - sp[j][0] < 2 ? sp[j][1] * 3.6 : null;
    });
  });
  return [xs, ...series];
}

setInterval(() => { if (state.chart) state.chart.setData(chartData(state.chartIds)); }, 250);
window.addEventListener('resize', () => rebuildChart());

// ---- messages -----------------------------------------------------------------------------
// A lap or split the page has already shown (the history after a reconnect repeats them).
const seenEvents = new Set();
function seenBefore(m) {
  const key = [m.type, m.skater, m.t, m.loop, m.from_loop, m.lap].join('|');
  if (seenEvents.has(key)) return true;
  seenEvents.add(key);
  return false;
}

function onMessage(m) {
  switch (m.type) {
    case 'hello':
      state.rink = m.rink; state.loops = m.loops; rinkBackground = null;
      document.getElementById('rink-name').textContent = m.rink.name;
      m.skaters.forEach(s => skater(s.id, s.name));
      renderSolo();
      break;
    case 'history':  // right after hello: the session so far (laps, splits, the last 60 s of speed)
      // Merged with what the page has (after a reconnect the daemon may have restarted with
      // nothing): events it already shows are skipped, speeds before the history's kept.
      state.loadingHistory = true;
      for (const h of m.skaters) {
        const sk = skater(h.skater);
        if (h.speeds.length) sk.speeds = sk.speeds.filter((p) => p[0] < h.speeds[0][0]).concat(h.speeds);
        h.events.forEach(onMessage);
      }
      state.splits.sort((a, b) => a.t - b.t);
      state.loadingHistory = false;
      ++state.histories;
      renderSplits();
      renderSolo();
      break;
    case 'estimates':  // one frame: every skater's latest, then the events since the last frame
      m.estimates.forEach(onMessage);
      (m.events || []).forEach(onMessage);
      break;
    case 'estimate': {
      const sk = skater(m.skater);
      const arrival = Date.now();
      // Server time → page time: the smallest arrival − t seen (network delay is one-sided).
      const off = arrival - m.t * 1000;
      state.clockOffsetMs = state.clockOffsetMs === null ? off : Math.min(state.clockOffsetMs + 0.05, off);
      sk.est.push(m); if (sk.est.length > 20) sk.est.shift();
      sk.trail.push({ x: m.x, y: m.y, t: m.t });
      while (sk.trail.length && m.t - sk.trail[0].t > TRAIL_S) sk.trail.shift();
      if (sk.traceLap !== m.lap) { sk.traceLap = m.lap; sk.lapTrace = []; }
      const last = sk.lapTrace[sk.lapTrace.length - 1];
      if (!last || Math.hypot(m.x - last.x, m.y - last.y) > 1) sk.lapTrace.push({ x: m.x, y: m.y, speed: m.speed });
      if (sk.lapTrace.length > 2000) sk.lapTrace.shift();
      sk.speeds.push([m.t, m.speed]);
      while (sk.speeds.length && m.t - sk.speeds[0][0] > CHART_S + 2) sk.speeds.shift();
      const r = sk.row;
      r.querySelector('.kmh').textContent = (m.speed * 3.6).toFixed(1);
      r.querySelector('.mps').textContent = m.speed.toFixed(2);
      r.querySelector('.lap').textContent = m.lap;
      r.querySelector('.dist').textContent = m.distance_m.toFixed(0);
      r.querySelector('.strokes').textContent = m.stroke_rate_hz !== undefined ? m.stroke_rate_hz.toFixed(2) : '–';
      r.querySelector('.src').textContent = m.source;
      r.querySelector('.sig').textContent = m.sigma_pos.toFixed(1);
      if (m.skater === soloId) renderSolo(m);
      break;
    }
    case 'lap': {
      if (seenBefore(m)) break;
      const sk = skater(m.skater);
      sk.lastLap = m.lap_time;
      sk.row.querySelector('.lastlap').textContent = m.lap_time.toFixed(2);
      state.splits.push({ t: m.t, skater: m.skater, kind: 'lap', from: 'lap ' + (m.lap - 1), to: 'lap ' + m.lap, time: m.lap_time });
      renderSplits();
      if (m.skater === soloId && !state.loadingHistory) renderSolo();
      break;
    }
    case 'split':
      if (seenBefore(m)) break;
      state.splits.push({ t: m.t, skater: m.skater, kind: m.source === 'fused' ? '100 m' : 'loops', from: m.from_loop, to: m.loop, time: m.split_time });
      if (state.splits.length > 5000) state.splits.shift();
      renderSplits();
      if (m.skater === soloId && !state.loadingHistory) renderSolo();
      break;
    case 'status': {
      const dec = m.decoders.map(d => `${d.id} ${d.connected ? 'connected' : 'DOWN'}` +
        (d.clock_offset_s !== undefined ? ` (clock ${d.clock_offset_s >= 0 ? '+' : ''}${d.clock_offset_s.toFixed(3)} s, ${d.clock_source})` : ''));
      const dev = m.devices.map(d => `${d.device} → ${state.skaters.get(d.skater)?.name || d.skater}: ${d.rate_hz.toFixed(0)} Hz, since ${fmtTime(d.first_seen)}`);
      const unk = m.unknown_devices.map(d => `${d.device} (${d.datagrams} datagrams)`);
      document.getElementById('status-decoders').textContent = dec.join(' · ') || 'none configured';
      document.getElementById('status-phones').textContent = dev.join(' · ') || 'none streaming';
      document.getElementById('status-unknown').textContent = unk.join(' · ') || 'none';
      break;
    }
  }
}

function connect() {
  const conn = document.getElementById('conn');
  // With listen.token set, the page is opened as /?token=T and passes it on.
  const token = new URLSearchParams(location.search).get('token');
  const ws = new WebSocket((location.protocol === 'https:' ? 'wss://' : 'ws://') + location.host + '/ws' +
                           (token ? '?token=' + encodeURIComponent(token) : ''));
  state.ws = ws;
  ws.onopen = () => {
    conn.textContent = 'live'; conn.className = 'live';
    // One frame of every skater 10 times a second (not one message per skater and estimate).
    ws.send(JSON.stringify({ type: 'subscribe', skaters: soloId ? [soloId] : '*', rate_hz: 10, frames: true }));
  };
  ws.onclose = () => {
    conn.textContent = 'connection to rinknavd lost — reconnecting…'; conn.className = 'down';
    setTimeout(connect, 1000);
  };
  ws.onmessage = (ev) => { try { onMessage(JSON.parse(ev.data)); } catch (e) { console.error('bad message', e); } };
}

document.getElementById('export').addEventListener('click', exportCsv);
if (soloId) document.body.classList.add('solo');
{
  const token = new URLSearchParams(location.search).get('token');
  if (token) document.getElementById('to-review').href = 'review?token=' + encodeURIComponent(token);
}
connect();
requestAnimationFrame(render);
