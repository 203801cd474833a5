// The coach's review in a real browser (Debian's Chromium, playwright-core): rinknavd serving
// /review over record_dirs holding the two arena sessions (tests/data/arenas, recorded from a
// simulator not ours) and a fresh rinknav-sim session, then the self-contained report of
// rinknav-analyze --html opened with every network request refused. Checks that the plots have
// drawn (canvas pixels: lines in the plot area, axis text beside it), the tables, hover, the
// comparison, CSV and PNG exports, deleting with the token only, and one A4 page per skater.
// Saves screenshots at 1280×800 and 820×1180 (an iPad); RINKNAV_UPDATE_SCREENSHOTS=1 also
// copies the README's two into clients/dashboard/screenshots/.
//   node review.mjs BIN_DIR SOURCE_DIR OUT_DIR
import { execFileSync } from 'node:child_process';
import { mkdtempSync, mkdirSync, readFileSync, writeFileSync, existsSync, copyFileSync, readdirSync, rmSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join } from 'node:path';
import { until, readJson, launchChromium, programs } from './harness.mjs';

const [binDir, sourceDir, outDir] = process.argv.slice(2);
const shots = join(outDir, 'screenshots');
mkdirSync(shots, { recursive: true });
function check(ok, what) { if (!ok) throw new Error(what); }

const dir = mkdtempSync(join(tmpdir(), 'rinknav-review-'));
const procs = programs(binDir);
const start = procs.start;
const arenas = join(sourceDir, 'tests/data/arenas');
const www = join(sourceDir, 'clients/dashboard');

// A daemon over a record_dir: the arena's config (its rink, loops, skaters), ports the kernel's.
async function daemonFor(arena, sessions, token) {
  const cfg = JSON.parse(readFileSync(join(arenas, `practice-${arena}.config.json`), 'utf8'));
  cfg.listen = { http: '127.0.0.1:0', imu_udp: '127.0.0.1:0', bridge_tcp: '127.0.0.1:0' };
  if (token) cfg.listen.token = token;
  cfg.record_dir = sessions;
  const cfgPath = join(dir, `config-${arena}.json`), ports = join(dir, `ports-${arena}.json`);
  writeFileSync(cfgPath, JSON.stringify(cfg, null, 2));
  start('rinknavd', ['--config', cfgPath, '--www', www, '--port-file', ports]);
  return (await until(`daemon ${arena}`, async () => readJson(ports), 10000)).http;
}

// In the page: each plot's canvas (uPlot) or map, whether it has drawn. Lines: pixels of several
// colours inside the plot area; axis text: dark pixels left of it and below it.
async function drawn(page, selector) {
  return page.$$eval(selector, (els) => els.map((el) => {
    const u = el.uplot, canvas = u ? u.ctx.canvas : el;
    const d = canvas.getContext('2d').getImageData(0, 0, canvas.width, canvas.height).data;
    const box = u ? u.bbox : { left: 0, top: 0, width: canvas.width, height: canvas.height };
    let inside = 0, left = 0, below = 0;
    const colours = new Set();
    for (let y = 0; y < canvas.height; y += 2) for (let x = 0; x < canvas.width; x += 2) {
      const i = (y * canvas.width + x) * 4;
      if (d[i + 3] < 128) continue;
      const dark = d[i] < 90 && d[i + 1] < 90 && d[i + 2] < 90;
      if (x >= box.left && x < box.left + box.width && y >= box.top && y < box.top + box.height) {
        ++inside; colours.add((d[i] >> 4) << 8 | (d[i + 1] >> 4) << 4 | (d[i + 2] >> 4));
      } else if (dark && x < box.left) ++left;
      else if (dark && y >= box.top + box.height) ++below;
    }
    return { inside, colours: colours.size, left, below, labels: u ? u.axes.map((a) => a.label || '') : [] };
  }));
}
function checkPlots(results, what, minColours) {
  check(results.length > 0, `${what}: no plot`);
  results.forEach((r, i) => {
    check(r.inside > 500 && r.colours >= minColours, `${what} #${i}: plot area not drawn ${JSON.stringify(r)}`);
    if (r.labels.length) {
      check(r.left > 30 && r.below > 30, `${what} #${i}: no axis text ${JSON.stringify(r)}`);
      check(r.labels.every((l) => l.length > 0), `${what} #${i}: an axis without a label ${JSON.stringify(r.labels)}`);
    }
  });
}

let browser;
let failed = false;
try {
  // GIVEN record_dirs with the arena sessions, and a fresh simulated session beside arena A's
  const dirA = join(dir, 'a'), dirB = join(dir, 'b');
  mkdirSync(dirA); mkdirSync(dirB);
  for (const [arena, to] of [['a', dirA], ['b', dirB]])
    writeFileSync(join(to, `practice-${arena}.session.jsonl`), execFileSync('xz', ['-dc', join(arenas, `practice-${arena}.session.jsonl.xz`)], { maxBuffer: 1 << 30 }));
  execFileSync(join(binDir, 'rinknav-sim'), ['--config', join(arenas, 'practice-a.config.json'), '--seed', '11', '--duration', '110',
    '--session', join(dirA, 'session-20261218-090000.jsonl')], { stdio: 'ignore' });
  const token = 'coach-0123456789';
  const portA = await daemonFor('a', dirA, token), portB = await daemonFor('b', dirB, null);

  browser = await launchChromium();
  const errors = [];
  const newPage = async (width, height) => {
    const page = await (await browser.newContext({ viewport: { width, height }, acceptDownloads: true, hasTouch: width < 1000 })).newPage();
    page.on('pageerror', (e) => errors.push(String(e)));
    page.on('dialog', (d) => d.accept());
    return page;
  };

  // WHEN the coach opens /review (with the arena's token): three sessions, the recording among them
  const page = await newPage(1280, 800);
  await page.goto(`http://127.0.0.1:${portA}/review?token=${token}`);
  await until('the session list', async () => (await page.$$('#sessions tbody tr')).length === 3, 10000);
  const names = await page.$$eval('#sessions tbody tr', (rows) => rows.map((r) => r.dataset.session));
  for (const n of ['practice-a.session.jsonl', 'session-20261218-090000.jsonl'])
    check(names.includes(n), `session ${n} not listed: ${names}`);
  check(await page.$$eval('#sessions tbody tr .delete', (b) => b.length) === 2, 'two delete buttons (not the recording)');
  await page.screenshot({ path: join(shots, 'review-list-1280.png') });

  // THEN opening the arena session shows every skater with laps, plots drawn
  await page.click('#sessions tr[data-session="practice-a.session.jsonl"] a.open');
  await page.waitForSelector('.skater .plot.overlay .uplot', { timeout: 30000 });
  await page.waitForFunction(() => document.querySelectorAll('.skater table.laps tbody tr').length >= 6);
  const skaterNames = await page.$$eval('.skater .skater-name', (els) => els.map((e) => e.textContent));
  for (const n of ['Gus', 'Hal', 'Jon']) check(skaterNames.includes(n), `skater ${n} missing: ${skaterNames}`);
  checkPlots(await drawn(page, '.skater .plot.overlay:has(.uplot)'), 'lap overlay', 6);
  checkPlots(await drawn(page, '#plot-diff-speed, #plot-diff-time'), 'comparison', 3);
  checkPlots(await drawn(page, '#map-a, #map-b, .skater canvas.best-map'), 'rink map', 12);
  // The lap table: decoder lap times, one best lap a skater, splits that add up to about the lap.
  const gus = await page.$$eval('.skater[data-skater="gus"] table.laps tbody tr', (rows) => rows.map((r) => ({
    best: r.classList.contains('best'), cells: [...r.cells].map((c) => c.textContent) })));
  check(gus.filter((r) => r.best).length === 1, `Gus: one best lap ${JSON.stringify(gus)}`);
  for (const r of gus.filter((x) => x.cells[3] !== '–')) {
    const sum = r.cells.slice(3, 7).reduce((a, c) => a + parseFloat(c), 0);
    check(Math.abs(sum - parseFloat(r.cells[1])) < 0.6, `Gus lap ${r.cells[0]}: splits ${sum} vs ${r.cells[1]}`);
  }
  // Hover: lap, station, speed and stroke rate under the pointer.
  const overlay = await page.$('.skater[data-skater="gus"] .plot.overlay .u-over');
  await overlay.scrollIntoViewIfNeeded();
  const box = await overlay.boundingBox();
  await page.mouse.move(box.x + box.width * 0.4, box.y + box.height * 0.5);
  const readout = await page.textContent('.skater[data-skater="gus"] .overlay-readout');
  check(/lap \d+ · \d+ m · \d+\.\d km\/h · (\d\.\d\d|–) strokes\/s/.test(readout), `hover readout: ${readout}`);
  // The comparison: the picked laps and the time won or lost at the finish.
  check(/At the finish A is \d+\.\d\d s (ahead of|behind) B/.test(await page.textContent('#compare-readout')), 'comparison readout');
  await page.selectOption('#compare-b', { index: 1 });
  await page.waitForFunction(() => document.querySelector('#map-b-caption').textContent.startsWith('B: '));
  // Exports: the laps CSV and a plot's PNG.
  const [csvDownload] = await Promise.all([page.waitForEvent('download'), page.click('.skater[data-skater="gus"] button.csv')]);
  const csv = readFileSync(await csvDownload.path(), 'utf8').split('\n');
  check(csv[0].startsWith('skater_id,skater,lap,lap_time_s,best,start_utc,split_0_100_m_s'), `CSV header: ${csv[0]}`);
  check(csv.filter((l) => l.startsWith('"gus","Gus",')).length === gus.length, `CSV rows: ${csv.join('|')}`);
  for (const button of ['.skater[data-skater="gus"] .plot-head button.png', '.skater[data-skater="gus"] button.map-png',
                        '#compare-panel button[data-plot="diff-time"]', '#compare-panel button[data-map="map-b"]']) {
    const [pngDownload] = await Promise.all([page.waitForEvent('download'), page.click(button)]);
    const png = readFileSync(await pngDownload.path());
    check(png.subarray(1, 4).toString() === 'PNG' && png.length > 5000, `PNG export of ${button}: ${png.length} bytes`);
  }
  await page.mouse.move(box.x + box.width * 0.62, box.y + box.height * 0.45);
  await (await page.$('.skater[data-skater="gus"]')).screenshot({ path: join(shots, 'review-laps-1280.png') });
  await (await page.$('#compare-panel')).screenshot({ path: join(shots, 'review-compare-1280.png') });
  // Printing: one A4 page a skater.
  await page.emulateMedia({ media: 'print' });
  const pdf = await page.pdf({ format: 'A4', printBackground: true });
  const pages = (pdf.toString('latin1').match(/\/Type\s*\/Page[^s]/g) || []).length;
  const withLaps = (await page.$$eval('.skater', (els) => els.length));
  check(pages === withLaps, `print: ${pages} A4 pages for ${withLaps} skaters`);
  await page.emulateMedia({ media: 'screen' });

  // WHEN the simulated session is opened: reviewed too; then deleted from the page (token given)
  await page.goto(`http://127.0.0.1:${portA}/review?token=${token}#session=session-20261218-090000.jsonl`);
  await page.waitForFunction(() => /session-20261218-090000\.jsonl/.test(document.querySelector('#review-summary').textContent) &&
    !document.querySelector('#review-panel').hidden, null, { timeout: 30000 });
  await page.waitForSelector('.skater .plot.overlay .uplot', { timeout: 30000 });
  checkPlots(await drawn(page, '.skater .plot.overlay:has(.uplot)'), 'simulated session overlay', 3);
  check(existsSync(join(dirA, 'session-20261218-090000.review.json')), `the review is kept beside the recording: ${readdirSync(dirA)}`);
  await page.goto(`http://127.0.0.1:${portA}/review?token=${token}`);
  await until('the list', async () => (await page.$$('#sessions tbody tr')).length === 3, 10000);
  await page.click('#sessions tr[data-session="session-20261218-090000.jsonl"] button.delete');
  await until('the deleted session to leave the list', async () => (await page.$$('#sessions tbody tr')).length === 2, 10000);
  check(!existsSync(join(dirA, 'session-20261218-090000.jsonl')), 'the deleted session is still on disk');
  // Without the token the page cannot read the sessions at all.
  const nopage = await newPage(1280, 800);
  await nopage.goto(`http://127.0.0.1:${portA}/review`);
  await until('the refusal', async () => /token required/.test(await nopage.textContent('#status')), 10000);

  // The second arena (9 loops, no token configured: no delete button), on an iPad in portrait.
  const ipad = await newPage(820, 1180);
  await ipad.goto(`http://127.0.0.1:${portB}/review`);
  await until('arena B\'s list', async () => (await ipad.$$('#sessions tbody tr')).length === 2, 10000);
  check(await ipad.$$eval('#sessions .delete', (b) => b.length) === 0, 'a delete button without listen.token');
  await ipad.click('#sessions tr[data-session="practice-b.session.jsonl"] a.open');
  await ipad.waitForSelector('.skater .plot.overlay .uplot', { timeout: 30000 });
  checkPlots(await drawn(ipad, '.skater .plot.overlay:has(.uplot)'), 'arena B overlay', 3);
  checkPlots(await drawn(ipad, '#map-a, #map-b'), 'arena B maps', 12);
  const fits = await ipad.evaluate(() => document.documentElement.scrollWidth <= window.innerWidth + 1);
  check(fits, 'the page is wider than the iPad');
  // A tap on the plot shows the readout (no hover on a tablet).
  const ipadOver = await ipad.$('.skater .plot.overlay .u-over');
  await ipadOver.scrollIntoViewIfNeeded();
  const ipadOverlay = await ipadOver.boundingBox();
  await ipad.touchscreen.tap(ipadOverlay.x + ipadOverlay.width * 0.5, ipadOverlay.y + ipadOverlay.height * 0.5);
  await until('the readout after a tap', async () => /km\/h/.test(await ipad.textContent('.overlay-readout')), 3000);
  await ipad.screenshot({ path: join(shots, 'review-ipad-820.png'), fullPage: true });

  // The mailed report: opened from a file, every network request refused, the same plots drawn.
  const report = join(dir, 'report.html');
  execFileSync(join(binDir, 'rinknav-analyze'), [join(dirB, 'practice-b.session.jsonl'), '--config',
    join(arenas, 'practice-b.config.json'), '--html', report], { stdio: 'ignore' });
  const offline = await newPage(1280, 800);
  const requested = [];
  await offline.route('**/*', (route) => {
    const url = route.request().url();
    if (url.startsWith('file:')) return route.continue();
    requested.push(url);
    return route.abort();
  });
  await offline.goto('file://' + report);
  await offline.waitForSelector('.skater .plot.overlay .uplot', { timeout: 10000 });
  checkPlots(await drawn(offline, '.skater .plot.overlay:has(.uplot)'), 'report overlay', 3);
  checkPlots(await drawn(offline, '#plot-diff-speed, #plot-diff-time'), 'report comparison', 3);
  check(requested.length === 0, `the report fetched ${requested}`);
  check(await offline.isHidden('header nav'), 'the report links to a server');

  check(errors.length === 0, `page errors: ${errors.join('; ')}`);
  if (process.env.RINKNAV_UPDATE_SCREENSHOTS === '1') {
    const committed = join(sourceDir, 'clients/dashboard/screenshots');
    mkdirSync(committed, { recursive: true });
    for (const f of ['review-laps-1280.png', 'review-compare-1280.png']) copyFileSync(join(shots, f), join(committed, f));
  }
  console.log(`review ok: ${readdirSync(shots).length} screenshots in ${shots}`);
} catch (e) {
  failed = true;
  console.error(`FAILED: ${e.message}`);
  procs.printLogs();
} finally {
  if (browser) await browser.close();
  procs.stopAll();
  if (!failed) rmSync(dir, { recursive: true, force: true });
}
process.exit(failed ? 1 : 0);
