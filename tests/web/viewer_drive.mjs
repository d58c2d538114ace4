// Drives the viewer in headless Chromium with playwright-core: loads it,
// reports console errors, scrubs, hovers and clicks a trajectory, zooms,
// and screenshots each state. Outside ctest; see viewer_check.sh.
//
//   NODE_PATH=/path/to/node_modules node tests/web/viewer_drive.mjs URL OUT_DIR
//
// With REPLAY_CMD set, it then ticks Live, runs that command (a replay into
// the same server) and checks that the live view received its frames.
import { execSync } from 'node:child_process';
import { createRequire } from 'node:module';
const require = createRequire(import.meta.url);
const { chromium } = require('playwright-core');

const [url, out] = process.argv.slice(2);
const browser = await chromium.launch({ executablePath: '/usr/bin/chromium', args: ['--no-sandbox'] });
const page = await browser.newPage({ viewport: { width: 1280, height: 800 } });
const errors = [];
page.on('console', (m) => { if (m.type() === 'error') errors.push(m.text()); });
page.on('pageerror', (e) => errors.push(String(e)));
await page.goto(url);
await page.waitForFunction(() => /tracks/.test(document.getElementById('status').textContent), null, { timeout: 10000 });
await page.waitForTimeout(500);
await page.screenshot({ path: `${out}/viewer.png` });

// Hover and click the first trajectory's middle point.
// A self-calibrated stream is drawn in one space (?space=, the page's state).
const calibration = await page.evaluate(() => {
  const el = document.getElementById('calibration');
  return el && !el.hidden ? el.textContent : null;
});
const target = await page.evaluate(async () => {
  const space = window.__moanaState.space;
  const r = await fetch(`/api/v1/trajectories?max_points=50&_size=1${space ? `&space=${space}` : ''}`);
  const t = (await r.json()).rows[0];
  return { x: t.x[Math.floor(t.x.length / 2)], y: t.y[Math.floor(t.y.length / 2)], id: t.id };
});
const screen = await page.evaluate(({ x, y }) => window.__moanaView.toScreen(x, y), target);
const box = await page.locator('#view').boundingBox();
await page.mouse.move(box.x + screen[0], box.y + screen[1]);
await page.waitForTimeout(200);
const tooltip = await page.locator('#tooltip').textContent();
await page.mouse.down(); await page.mouse.up();
await page.waitForTimeout(400);
const selection = await page.locator('#selection').textContent();
await page.screenshot({ path: `${out}/viewer-selected.png` });

// Wheel zoom around the cursor keeps the world point under it.
const before = await page.evaluate(({ sx, sy }) => window.__moanaView.toWorld(sx, sy), { sx: screen[0], sy: screen[1] });
await page.mouse.wheel(0, -400);
await page.waitForTimeout(200);
const after = await page.evaluate(({ sx, sy }) => window.__moanaView.toWorld(sx, sy), { sx: screen[0], sy: screen[1] });
await page.screenshot({ path: `${out}/viewer-zoomed.png` });

// Scrub to a quarter of the time range.
await page.locator('#time').fill('250');
await page.waitForTimeout(400);
const label = await page.locator('#time-label').textContent();
await page.screenshot({ path: `${out}/viewer-scrubbed.png` });

let live = null;
if (process.env.REPLAY_CMD) {
  await page.locator('#fit').click();
  await page.locator('#live').check();
  await page.waitForFunction(() => document.getElementById('status').textContent === 'live', null, { timeout: 10000 });
  execSync(process.env.REPLAY_CMD, { stdio: 'inherit' });
  await page.waitForFunction(() => /live #\d+/.test(document.getElementById('time-label').textContent), null, { timeout: 10000 });
  await page.waitForTimeout(1200);  // the track list refreshes once a second while live
  live = await page.locator('#time-label').textContent();
  await page.screenshot({ path: `${out}/viewer-live.png` });
}

console.log(JSON.stringify({ calibration, target: target.id, tooltip, selection: selection.slice(0, 120), zoom_drift_m: Math.hypot(before[0] - after[0], before[1] - after[1]), label, live, errors }, null, 1));
await browser.close();
if (errors.length) process.exit(1);
