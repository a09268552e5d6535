// Drive the imurig viewer page in headless Chromium (playwright-core) for tests/test_viewer.py.
//
//   node tests/viewer_probe.mjs PLAN.json
//
// PLAN: {"url": ..., "chromium": "/usr/bin/chromium", "width": 800, "height": 600,
//        "steps": [{"eval": "js expression"}, {"screenshot": "path.png"}, ...]}
// Each "eval" expression is evaluated in the page after window.imurigViewer is ready (promises
// are awaited); its value goes into "results". Prints one JSON object on stdout:
// {"ready", "error", "console": [{type, text}], "pageErrors": [...], "failed": [...],
//  "results": [...]}.
import fs from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import { createRequire } from 'node:module';

const plan = JSON.parse(fs.readFileSync(process.argv[2], 'utf8'));
const require = createRequire(plan.nodeModules ? path.join(plan.nodeModules, 'x.js')
  : import.meta.url);
const { chromium } = require('playwright-core');

const profile = fs.mkdtempSync(path.join(os.tmpdir(), 'imurig-probe-'));
const out = { ready: false, error: null, console: [], pageErrors: [], failed: [], results: [] };
let context;
try {
  context = await chromium.launchPersistentContext(profile, {
    executablePath: plan.chromium || '/usr/bin/chromium',
    headless: true,
    viewport: { width: plan.width || 800, height: plan.height || 600 },
    args: ['--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
      '--disable-background-networking', '--disable-component-update', '--disable-sync',
      '--enable-unsafe-swiftshader'],
  });
  const page = context.pages()[0] || await context.newPage();
  page.on('console', (m) => out.console.push({ type: m.type(), text: m.text() }));
  page.on('pageerror', (e) => out.pageErrors.push(String(e)));
  page.on('requestfailed', (r) => {
    out.failed.push(`${r.failure() && r.failure().errorText} ${r.url()}`);
  });
  page.on('response', (r) => {
    if (r.status() >= 400) out.failed.push(`${r.status()} ${r.url()}`);
  });
  await page.goto(plan.url);
  await page.waitForFunction(() => window.imurigViewer &&
    (window.imurigViewer.ready || window.imurigViewer.error), null,
  { timeout: plan.timeout || 60000 });
  out.ready = await page.evaluate(() => window.imurigViewer.ready);
  out.error = await page.evaluate(() => window.imurigViewer.error);
  if (out.ready) {
    for (const step of plan.steps || []) {
      if (step.eval !== undefined) {
        out.results.push(await page.evaluate(`(async () => (${step.eval}))()`));
      } else if (step.screenshot) {
        await page.evaluate(() => window.imurigViewer.nextFrame());
        await page.screenshot({ path: step.screenshot });
        out.results.push(step.screenshot);
      }
    }
  }
} catch (e) {
  out.error = String((e && e.stack) || e);
} finally {
  if (context) await context.close();
  fs.rmSync(profile, { recursive: true, force: true });
}
process.stdout.write(JSON.stringify(out));
