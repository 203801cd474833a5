// The coach dashboard in a real browser: rinknavd and rinknav-sim on loopback, Debian's
// Chromium driven by playwright-core. Checks what a coach relies on: skaters named and moving
// with speeds shown, the status bar, a lap in the lap table, CSV export, a page opened
// mid-session showing the session so far (tables fitting 1280 px, names never over each
// other), the one-skater page, and the page noticing a lost connection and reconnecting by
// itself. Saves screenshots.
//   node dashboard.mjs BIN_DIR SOURCE_DIR OUT_DIR
import { mkdtempSync, readFileSync, writeFileSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join } from 'node:path';
import { sleep, until, readJson, launchChromium, programs } from './harness.mjs';

const [binDir, sourceDir, outDir] = process.argv.slice(2);

const dir = mkdtempSync(join(tmpdir(), 'rinknav-browser-'));
const cfg = JSON.parse(readFileSync(join(sourceDir, 'config/sormarka.json'), 'utf8'));
// Every port is the kernel's choice (0), read back from the programs' port files: the
// simulator's decoders first, then the daemon, which dials them and whose UDP port the
// simulator reads from the daemon's port file.
cfg.listen = { http: '127.0.0.1:0', imu_udp: '127.0.0.1:0', bridge_tcp: '127.0.0.1:0' };
for (const d of cfg.decoders) d.port = 0;
cfg.record_dir = join(dir, 'sessions');
const simCfgPath = join(dir, 'sim-config.json'), cfgPath = join(dir, 'config.json');
const simPorts = join(dir, 'sim-ports.json'), daemonPorts = join(dir, 'daemon-ports.json');
writeFileSync(simCfgPath, JSON.stringify(cfg, null, 2));
const procs = programs(binDir);
const start = procs.start;
const www = join(sourceDir, 'clients/dashboard');
let daemon, httpPort;
let browser;
let failed = false;
try {
  start('rinknav-sim', ['--config', simCfgPath, '--port-file', simPorts, '--imu-port-file', daemonPorts]);
  const decoderPorts = (await until('the simulator\'s decoders', async () => readJson(simPorts), 10000)).decoders;
  for (const d of cfg.decoders) d.port = decoderPorts[d.id];
  writeFileSync(cfgPath, JSON.stringify(cfg, null, 2));
  daemon = start('rinknavd', ['--config', cfgPath, '--www', www, '--port-file', daemonPorts]);
  const ports = await until('the daemon\'s ports', async () => readJson(daemonPorts), 10000);
  httpPort = ports.http;
  // The restarted daemon binds the same ports, as a restarted server at a rink does.
  cfg.listen = { http: `127.0.0.1:${ports.http}`, imu_udp: `127.0.0.1:${ports.imu_udp}`, bridge_tcp: `127.0.0.1:${ports.bridge_tcp}` };
  writeFileSync(cfgPath, JSON.stringify(cfg, null, 2));
  browser = await launchChromium();
  const errors = [];
  const page = await (await browser.newContext({ viewport: { width: 1400, height: 950 }, acceptDownloads: true })).newPage();
  page.on('pageerror', (e) => errors.push(String(e)));
  await until('the page to load', async () => {
    try { await page.goto(`http://127.0.0.1:${httpPort}/`, { timeout: 2000 }); return true; } catch { return false; }
  }, 20000);

  // Beside the page, the test's own subscriber: every estimate the server sends, to compare
  // what the page shows with (a second page, so that it is the browser's WebSocket too).
  const probe = await (await browser.newContext()).newPage();
  await probe.goto(`http://127.0.0.1:${httpPort}/healthz`);
  await probe.evaluate((url) => {
    window.sent = [];
    const ws = new WebSocket(url);
    ws.onopen = () => ws.send(JSON.stringify({ type: 'subscribe', skaters: '*', rate_hz: 0 }));
    ws.onmessage = (ev) => {
      const m = JSON.parse(ev.data);
      if (m.type === 'estimate') { window.sent.push(m); if (window.sent.length > 5000) window.sent.splice(0, 1000); }
    };
  }, `ws://127.0.0.1:${httpPort}/ws`);
  // The estimate the page shows last for a skater, and the message the server sent for it.
  const shownAndSent = async (who) => {
    const shown = await page.evaluate((id) => state.skaters.get(id).est.at(-1), who);
    const sent = await probe.evaluate(({ id, t }) => window.sent.find((m) => m.skater === id && m.t === t), { id: who, t: shown.t });
    return { shown, sent };
  };

  // Skaters named from hello, live, and the uPlot chart drawn.
  await until('the connection', async () => (await page.textContent('#conn')) === 'live', 10000);
  const names = await page.$$eval('#skaters tbody tr .name', (els) => els.map((e) => e.textContent));
  for (const n of ['Ada', 'Bjørn', 'Cato', 'Dina']) if (!names.includes(n)) throw new Error(`skater ${n} missing: ${names}`);
  await page.waitForSelector('#chart .uplot', { timeout: 5000 });

  // Moving: speeds above 15 km/h for the three phones and the no-phone skater, distances growing.
  const speeds = async () => page.$$eval('#skaters tbody tr', (rows) => rows.map((r) => parseFloat(r.querySelector('.kmh').textContent)));
  await until('skaters skating', async () => (await speeds()).filter((v) => v > 15).length >= 4, 60000);
  const dist = async () => page.$$eval('#skaters tbody tr .dist', (els) => els.map((e) => parseFloat(e.textContent) || 0));
  const d0 = await dist();
  await until(`every distance to grow from ${d0}`, async () => (await dist()).every((v, i) => v > d0[i] + 5), 5000);
  const sources = await page.$$eval('#skaters tbody tr .src', (els) => els.map((e) => e.textContent));
  if (!sources.includes('fused')) throw new Error(`no skater fused: ${sources}`);

  // Each skater's speed in the table is the speed of the estimate the server sent for her at
  // the time the page last heard of her (the page subscribes at 10 Hz, the probe gets every
  // estimate), to the table's 2 decimals.
  for (const id of ['s1', 's2', 's4']) {
    let seen = null;
    await until(`${id}'s table speed to be the one the server sent`, async () => {
      const { shown, sent } = await shownAndSent(id);
      seen = { shown: await page.textContent(`#skater-${id} .mps`), t: shown.t };
      return sent && sent.speed.toFixed(2) === seen.shown;
    }, 5000).catch((e) => { throw new Error(`${e.message}: shown ${JSON.stringify(seen)}`); });
  }
  // The speed chart has points: its time axis and a skater's series hold data.
  const chartPoints = await page.evaluate(() => ({ t: state.chart.data[0].length,
    values: state.chart.data.slice(1).map((series) => series.filter((v) => v !== null && v !== undefined).length) }));
  if (!(chartPoints.t > 20 && chartPoints.values.some((n) => n > 20))) throw new Error(`speed chart: ${JSON.stringify(chartPoints)}`);

  // Status bar: the five decoders with their clock offsets, the three phones with their rate.
  const decoders = await page.textContent('#status-decoders');
  if ((decoders.match(/connected \(clock/g) || []).length !== 5) throw new Error(`status bar decoders: ${decoders}`);
  const phones = await page.textContent('#status-phones');
  // (and since when each streams: the status's first_seen, as a clock time)
  if (!/ada-iphone → Ada: (9\d|10\d) Hz, since \d{1,2}[:.]\d\d[:.]\d\d/.test(phones)) throw new Error(`status bar phones: ${phones}`);

  // A lap in the lap table (decoder times), then fused 100 m splits.
  await until('a lap in the table', async () => (await page.$$('#splits tr.kind-lap')).length > 0, 90000);
  const lapRow = await page.$eval('#splits tr.kind-lap', (r) => [...r.cells].map((c) => c.textContent));
  const lapTime = parseFloat(lapRow[5]);
  if (!(lapTime > 20 && lapTime < 60)) throw new Error(`implausible lap: ${lapRow}`);
  await until('a fused 100 m split', async () => (await page.$$('#splits tr.kind-100m')).length > 0, 30000);

  // A coach who opens the page now (at 1280×800) sees the session so far at once: the laps
  // table, every last lap, the speed chart's last minute; the tables fit; no name covers another.
  const late = await (await browser.newContext({ viewport: { width: 1280, height: 800 } })).newPage();
  late.on('pageerror', (e) => errors.push(String(e)));
  await late.goto(`http://127.0.0.1:${httpPort}/`);
  await until('the late page to have the laps so far', async () => (await late.$$('#splits tr.kind-lap')).length > 0, 3000);
  const lateLaps = await late.$$eval('#skaters tbody tr .lastlap', (els) => els.map((e) => e.textContent));
  const earlyLaps = await page.$$eval('#skaters tbody tr .lastlap', (els) => els.map((e) => e.textContent));
  if (JSON.stringify(lateLaps) !== JSON.stringify(earlyLaps)) throw new Error(`last laps: late page ${lateLaps}, first page ${earlyLaps}`);
  const lateChart = await late.evaluate(() => Math.max(...state.order.map((id) => state.skaters.get(id).speeds.length)));
  if (lateChart < 100) throw new Error(`the late page's chart has ${lateChart} speeds of the last minute`);
  const overflow = await late.evaluate(() => ['#skaters-panel', '#laps-panel'].map((id) => {
    const el = document.querySelector(id);
    return el.scrollWidth - el.clientWidth;
  }));
  if (overflow.some((px) => px > 1)) throw new Error(`tables cut off at 1280 px: ${overflow} px over`);
  await late.waitForTimeout(300);
  const overlaps = await late.evaluate(() => {
    const boxes = state.order.map((id) => state.skaters.get(id).labelBox).filter(Boolean);
    let n = 0;
    for (let i = 0; i < boxes.length; ++i) for (let j = 0; j < i; ++j) {
      const a = boxes[i], b = boxes[j];
      if (a.x < b.x + b.w && b.x < a.x + a.w && a.y - a.h < b.y && b.y - b.h < a.y) ++n;
    }
    return { n, boxes: boxes.length };
  });
  if (overlaps.n || overlaps.boxes < 4) throw new Error(`skater names on the rink: ${JSON.stringify(overlaps)}`);
  await late.screenshot({ path: join(outDir, 'dashboard-1280.png') });
  // The page for one skater (a phone handed to her): name, big speed, her last lap.
  const solo = await (await browser.newContext({ viewport: { width: 390, height: 844 } })).newPage();
  solo.on('pageerror', (e) => errors.push(String(e)));
  await solo.goto(`http://127.0.0.1:${httpPort}/?skater=s1`);
  await until('the skater page', async () => /^\d+\.\d$/.test(await solo.textContent('#solo-kmh')), 5000);
  if ((await solo.textContent('#solo-name')) !== 'Ada') throw new Error('the skater page names someone else');
  if (!/^\d+\.\d\d$/.test(await solo.textContent('#solo-laptime'))) throw new Error(`solo last lap: ${await solo.textContent('#solo-laptime')}`);
  if (!(await solo.isVisible('#solo-kmh')) || (await solo.isVisible('#rink'))) throw new Error('the skater page shows the coach\'s panels');
  await solo.screenshot({ path: join(outDir, 'dashboard-skater.png') });
  await late.close(); await solo.close();

  // The dot is where the server's x, y say: with the daemon paused, the page keeps its last
  // estimates on screen, and the canvas pixel at the server's position for each skater's last
  // shown estimate (the rink frame mapped as README "Rink frame" and the page's fit-to-canvas
  // scale say) has that skater's colour.
  process.kill(daemon.pid, 'SIGSTOP');
  try {
    const lastShown = () => page.evaluate(() => state.order.map((id) => state.skaters.get(id).est.at(-1)?.t));
    let before = await lastShown();
    await until('the page to have its last estimates', async () => {
      const now = await lastShown();
      const settled = JSON.stringify(now) === JSON.stringify(before);
      before = now;
      return settled;
    }, 5000);
    // The position is the one the server sent (the probe has every estimate) for the estimate
    // the page shows last: the page subscribes at 10 Hz, so its last can be older than the
    // server's last 12 (120 ms) on a loaded machine, as ctest running the bridge's tests beside
    // it once made it. The page draws 150 ms behind its clock, on its own frames: the dot is
    // waited for, as a condition; a dot that is off stays off and fails.
    for (const id of ['s1', 's2', 's4']) {
      const { shown, sent } = await shownAndSent(id);
      if (!sent) throw new Error(`the page shows an estimate of ${id} (t ${shown.t}) the server did not send`);
      const at = [sent.x, sent.y];
      const dotAt = () => page.evaluate(({ who, at: [x, y] }) => {
        const canvas = document.getElementById('rink');
        const r = state.rink;  // the hello's rink
        const outer = r.inner_radius_m + 2 * r.lane_width_m + 1;
        const scale = Math.min(canvas.width / (r.straight_m + 2 * outer + 4), canvas.height / (2 * outer + 4));
        const colour = state.skaters.get(who).color;
        const want = [1, 3, 5].map((k) => parseInt(colour.slice(k, k + 2), 16));
        const g = canvas.getContext('2d');
        const px = g.getImageData(Math.round(canvas.width / 2 + x * scale), Math.round(canvas.height / 2 - y * scale), 1, 1).data;
        // The dot is opaque; the trail through the same point is drawn at half alpha.
        return px[3] >= 250 && want.every((v, k) => Math.abs(px[k] - v) <= 12);
      }, { who: id, at });
      await until(`a dot of ${id} at the server's position ${JSON.stringify(at)} for the estimate shown`, dotAt, 5000);
    }
    // Two skaters at one spot (as at the finish loop): their names are stacked, not printed over
    // each other. Bjørn is put where Ada is (the daemon paused, nothing moves them).
    const stacked = await page.evaluate(async () => {
      const ada = state.skaters.get('s1'), bjorn = state.skaters.get('s2');
      bjorn.est = ada.est.map((e) => Object.assign({}, e, { skater: 's2' }));
      bjorn.trail = [];
      await new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r)));
      return [ada.labelBox, bjorn.labelBox];
    });
    const [la, lb] = stacked;
    if (la.x < lb.x + lb.w && lb.x < la.x + la.w && la.y - la.h < lb.y && lb.y - lb.h < la.y)
      throw new Error(`names of two skaters at one spot overlap: ${JSON.stringify(stacked)}`);
  } finally {
    process.kill(daemon.pid, 'SIGCONT');
  }

  // Follow one skater: the table filters to them; the CSV export holds the lap.
  await page.click('#skater-s1');
  if ((await page.textContent('#table-skater')) !== 'Ada') throw new Error('selection did not apply');
  const rowsShown = await page.$$eval('#splits tbody tr', (rows) => rows.map((r) => r.cells[1].textContent));
  if (!rowsShown.length || rowsShown.some((who) => who !== 'Ada')) throw new Error(`the laps table shows others: ${rowsShown}`);
  const [download] = await Promise.all([page.waitForEvent('download'), page.click('#export')]);
  const csv = readFileSync(await download.path(), 'utf8');
  if (!csv.startsWith('utc_time,skater_id,skater,kind,from,to,time_s\n') || !/,"s1","Ada",(lap|loops|100 m),/.test(csv))
    throw new Error(`CSV export: ${csv.slice(0, 300)}`);
  await sleep(1500);  // not a wait for anything: the lap trace and chart get a few more points for the picture
  await page.screenshot({ path: join(outDir, 'dashboard.png') });

  // The connection drops and comes back (Wi-Fi): the history it gets again repeats laps the page
  // shows; none is shown twice.
  const lapRowKeys = () => page.$$eval('#splits tr.kind-lap', (rows) => rows.map((r) => r.cells[1].textContent + r.cells[4].textContent));
  const before = await lapRowKeys();
  const histories = await page.evaluate(() => state.histories);
  await page.evaluate(() => state.ws.close());
  await until('the history after the reconnect', async () => page.evaluate((n) => state.histories > n, histories), 10000);
  const after = await lapRowKeys();
  if (new Set(after).size !== after.length || before.some((k) => !after.includes(k)))
    throw new Error(`laps after a reconnect: ${JSON.stringify(before)} then ${JSON.stringify(after)}`);

  // The daemon goes away: the page says so; it comes back: the page is live again by itself.
  daemon.kill('SIGTERM');
  await until('the page to notice the lost connection', async () => /lost/.test(await page.textContent('#conn')), 10000);
  const lastBefore = await page.evaluate(() => state.skaters.get('s1').est.at(-1).t);
  daemon = start('rinknavd', ['--config', cfgPath, '--www', www]);
  await until('the page to reconnect', async () => (await page.textContent('#conn')) === 'live', 20000);
  // AND estimates flow again: newer than the last before the restart, and shown
  await until('estimates after the reconnect', async () => page.evaluate((t) => state.skaters.get('s1').est.at(-1).t > t + 1, lastBefore), 20000);
  if (errors.length) throw new Error(`page errors: ${errors.join('; ')}`);
  console.log(`dashboard ok: lap ${lapTime.toFixed(2)} s, screenshot ${join(outDir, 'dashboard.png')}`);
} catch (e) {
  failed = true;
  console.error(`FAILED: ${e.message}`);
  procs.printLogs();
} finally {
  if (browser) await browser.close();
  procs.stopAll();
}
process.exit(failed ? 1 : 0);
