// What both browser tests need: Debian's Chromium through playwright-core (no browser
// download), condition waits with deadlines, and the programs under test as child processes
// whose stderr is kept for the failure report.
import { spawn } from 'node:child_process';
import { existsSync, readFileSync } from 'node:fs';
import { join } from 'node:path';

export const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

export async function until(what, fn, timeoutMs, everyMs = 250) {
  const end = Date.now() + timeoutMs;
  for (;;) {
    const v = await fn();
    if (v) return v;
    if (Date.now() > end) throw new Error(`timed out waiting for ${what}`);
    await sleep(everyMs);
  }
}

export const readJson = (path) => (existsSync(path) ? JSON.parse(readFileSync(path, 'utf8')) : null);

// Headless Chromium, or throws saying what to install (thrown, not exited: the test's finally
// then stops the programs it started; an exit here left its daemon and simulator running).
export async function launchChromium() {
  let chromium;
  try {
    ({ chromium } = await import('playwright-core'));
  } catch {
    throw new Error('playwright-core is missing: run `npm ci` in tests/browser (scripts/test does)');
  }
  const executablePath = process.env.CHROMIUM || '/usr/bin/chromium';
  if (!existsSync(executablePath)) throw new Error(`no browser at ${executablePath}: apt-get install chromium (scripts/test does)`);
  return chromium.launch({
    executablePath,
    args: ['--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run', '--disable-background-networking',
           '--disable-component-update', '--disable-sync'],
  });
}

// The programs a test starts (binDir/name), killed by stopAll(); each keeps its stderr.
export function programs(binDir) {
  const children = [];
  return {
    children,
    start(name, args) {
      const p = spawn(join(binDir, name), args, { stdio: ['ignore', 'ignore', 'pipe'] });
      let log = '';
      p.stderr.on('data', (b) => { log += b; });
      p.log = () => log;
      children.push(p);
      return p;
    },
    printLogs() {
      for (const c of children) console.error(`--- ${c.spawnargs[0]} stderr (tail)\n${c.log().slice(-2000)}`);
    },
    stopAll() { for (const c of children) c.kill('SIGTERM'); },
  };
}
