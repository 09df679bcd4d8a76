// The dashboard in a real headless Chromium against a real `mudcrack serve` with a real
// small sweep. Run from the repository root:
//
//   npm ci --prefix web/tests
//   MUDCRACK_BIN=target/debug/mudcrack node --test web/tests/dashboard.test.mjs
//
// (`cargo test --workspace -- --include-ignored` runs it through tests/dashboard.rs.) Chromium is Debian's /usr/bin/chromium (CHROMIUM overrides it);
// screenshots go to test-artifacts/dashboard/.

import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { spawn } from 'node:child_process';
import { mkdtempSync, mkdirSync, rmSync } from 'node:fs';
import { createServer } from 'node:net';
import { tmpdir } from 'node:os';
import { dirname, join, resolve } from 'node:path';
import { fileURLToPath } from 'node:url';
import { chromium } from 'playwright-core';

const ROOT = resolve(dirname(fileURLToPath(import.meta.url)), '..', '..');
const BIN = process.env.MUDCRACK_BIN || join(ROOT, 'target', 'debug', 'mudcrack');
const SHOTS = join(ROOT, 'test-artifacts', 'dashboard');
const CHROMIUM = process.env.CHROMIUM || '/usr/bin/chromium';

// Tiny samples: a case runs in about a second. Two radii, two seeds each: the plot has a
// mean and a spread, the thumbnails four pictures.
const SWEEP = {
  name: 'browser test: basal particle radius',
  base: { 'sample.length_mm': 8, 'sample.height_mm': 4, 'drying.w_final_pct': 22 },
  vary: { 'base.particle_radius_mm': [0.1, 0.3] },
  replicates: 2,
};
// A tiny Morris study: 3 trajectories over 2 factors, 2 seeds per point (18 cases).
const MORRIS_SWEEP = {
  name: 'browser test: morris',
  base: { 'sample.length_mm': 6, 'sample.height_mm': 3, 'drying.w_final_pct': 25 },
  mode: 'morris',
  vary: { 'base.bond_factor': { from: 0.5, to: 2, log: true }, 'drying.alpha': { from: 0.07, to: 0.1 } },
  trajectories: 3,
  replicates: 2,
};
// A calibration on a 6 x 3 mm specimen: each of its tensile tests takes well under a second.
const CALIBRATION = {
  name: 'browser test: calibration',
  base: { 'tensile.length_mm': 6, 'tensile.width_mm': 3, 'tensile.grip_mm': 1 },
  targets: {
    sigma_t_kpa: { offset: 0, scale: 680.143, rate: 0.124 },
    e_mpa: { offset: 0.736, scale: 229.3, rate: 0.27 },
    w_pct: [16.4, 21.3, 26.2],
  },
  seeds: [1],
};
// Out of range: the server names the field.
const BAD_SWEEP = {
  name: 'browser test: bad',
  base: { 'sample.length_mm': -8, 'sample.height_mm': 4 },
  vary: { 'base.particle_radius_mm': [0.1, 0.3] },
};

let server, serverLog = '', base, dataDir, browser, page, sweepId, cases;
const pageErrors = [];
// The answers of 400 or more that a test provokes on purpose; any other is an error.
const EXPECTED_FAILURES = [
  { method: 'POST', path: /^\/api\/sweeps$/, status: 422 }, // the bad sweep of the submit form
  { method: 'POST', path: /^\/api\/calibrations$/, status: 422 }, // the bad calibration
];

function freePort() {
  return new Promise((ok, fail) => {
    const s = createServer();
    s.once('error', fail);
    s.listen(0, '127.0.0.1', () => { const { port } = s.address(); s.close(() => ok(port)); });
  });
}

async function waitFor(what, fn, timeoutMs, everyMs = 250) {
  const end = Date.now() + timeoutMs;
  let last;
  while (Date.now() < end) {
    try { const v = await fn(); if (v) return v; } catch (e) { last = e; }
    await new Promise((r) => setTimeout(r, everyMs));
  }
  throw new Error(`timed out waiting for ${what}${last ? `: ${last.message}` : ''}\n--- server log (tail) ---\n${serverLog.slice(-3000)}`);
}

async function shot(name, fullPage = true) {
  await page.screenshot({ path: join(SHOTS, `${name}.png`), fullPage });
}

/** Every <img> matched is loaded with pixels; returns their count. */
async function imagesLoaded(selector) {
  return page.$$eval(selector, (imgs) => (imgs.length && imgs.every((i) => i.complete && i.naturalWidth > 0) ? imgs.length : 0));
}

before(async () => {
  mkdirSync(SHOTS, { recursive: true });
  dataDir = mkdtempSync(join(tmpdir(), 'mudcrack-dashboard-'));
  const port = await freePort();
  base = `http://127.0.0.1:${port}`;
  server = spawn(BIN, ['serve', '--data', dataDir, '--bind', `127.0.0.1:${port}`, '--workers', '2'], {
    cwd: ROOT,
    env: { ...process.env, RUST_LOG: process.env.RUST_LOG || 'info' },
    stdio: ['ignore', 'pipe', 'pipe'],
  });
  const keep = (d) => { serverLog = (serverLog + d).slice(-20000); };
  server.stdout.on('data', keep);
  server.stderr.on('data', keep);
  server.on('exit', (code) => keep(`\n[server exited: ${code}]\n`));
  await waitFor('the server to answer /api/health', async () => (await fetch(`${base}/api/health`)).ok, 30000);

  browser = await chromium.launch({
    executablePath: CHROMIUM,
    headless: true,
    args: ['--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run', '--disable-background-networking',
      '--disable-component-update', '--disable-sync', '--disable-dev-shm-usage'],
  });
  page = await browser.newPage({ viewport: { width: 1280, height: 900 } });
  page.on('pageerror', (e) => pageErrors.push(`pageerror: ${e.message}`));
  // The browser logs every failed request as "Failed to load resource"; those are judged by
  // their responses below, so that an expected one is no error and any other is.
  page.on('console', (m) => { if (m.type() === 'error' && !/Failed to load resource/.test(m.text())) pageErrors.push(`console: ${m.text()}`); });
  page.on('response', (r) => {
    if (r.status() < 400) return;
    const { pathname } = new URL(r.url());
    const method = r.request().method();
    if (!EXPECTED_FAILURES.some((e) => e.method === method && e.path.test(pathname) && e.status === r.status())) {
      pageErrors.push(`response: ${method} ${pathname} answered ${r.status()}`);
    }
  });
  page.setDefaultTimeout(20000);
});

after(async () => {
  if (browser) await browser.close();
  if (server && server.exitCode === null) {
    server.kill('SIGTERM');
    await new Promise((r) => { const t = setTimeout(() => { server.kill('SIGKILL'); r(); }, 10000); server.once('exit', () => { clearTimeout(t); r(); }); });
  }
  if (dataDir) rmSync(dataDir, { recursive: true, force: true });
});

test('the dashboard is served at /', async () => {
  const res = await fetch(`${base}/`);
  assert.equal(res.status, 200);
  assert.match(await res.text(), /app\.js/, 'the dashboard index.html, not a placeholder');
  for (const f of ['/app.js', '/style.css', '/vendor/uPlot.iife.min.js', '/vendor/uPlot.min.css']) {
    assert.equal((await fetch(`${base}${f}`)).status, 200, f);
  }
});

test('a sweep submitted through the form appears in the list and reaches 100 %', async () => {
  await page.goto(`${base}/#/submit`);
  await page.fill('#sweep-json', JSON.stringify(SWEEP, null, 2));
  await page.click('#submit-sweep');
  await page.waitForSelector('#submit-result .ok');
  const href = await page.getAttribute('#submit-result .ok a', 'href');
  sweepId = Number(href.match(/#\/sweeps\/(\d+)/)[1]);
  assert.ok(sweepId > 0);

  await page.goto(`${base}/#/`);
  const row = `tr[data-sweep="${sweepId}"]`;
  await page.waitForSelector(row);
  assert.match(await page.textContent(`${row} td:nth-child(2)`), /basal particle radius/);
  assert.equal((await page.textContent(`${row} td:nth-child(3)`)).trim(), '4');
  await shot('sweeps-running');
  // The page updates itself (server-sent events or polling): no reload.
  await waitFor('the sweep list to show 100 %', async () => (await page.textContent(`${row} .progress .label`)).trim() === '100 %', 240000, 500);
  assert.match(await page.textContent(`${row} td:nth-child(4)`), /4 done/);
  assert.equal((await page.textContent(`${row} td:nth-child(6)`)).trim(), 'finished');
  await shot('sweeps');
  cases = await (await fetch(`${base}/api/sweeps/${sweepId}/cases`)).json();
  assert.equal(cases.length, 4);
});

test('the sweep page draws its plot, table and thumbnails', async () => {
  await page.goto(`${base}/#/sweeps/${sweepId}`);
  await page.waitForSelector('#sweep-plot .uplot canvas');
  const canvas = await page.$eval('#sweep-plot .uplot canvas', (c) => ({ w: c.width, h: c.height }));
  assert.ok(canvas.w > 100 && canvas.h > 100, `plot canvas ${JSON.stringify(canvas)}`);
  // Mean, min and max of one group: three series beside x.
  const legend = await page.$$eval('#sweep-plot .u-legend .u-series', (s) => s.map((e) => e.textContent));
  assert.ok(legend.some((t) => /mean/.test(t)), `legend ${legend}`);
  assert.equal(await page.$$eval('#cases-table tbody tr', (r) => r.length), 4);
  const n = await waitFor('the four thumbnails to load', () => imagesLoaded('#thumbs img'), 30000);
  assert.equal(n, 4);
  // Thumbnails in parameter order.
  const captions = await page.$$eval('#thumbs figcaption', (f) => f.map((e) => e.textContent));
  assert.match(captions[0], /= 0\.1/);
  assert.match(captions[3], /= 0\.3/);
  // Sorting the table by seed: ascending, then (clicked again) descending.
  const seeds = () => page.$$eval('#cases-table', ([t]) => {
    const col = [...t.querySelectorAll('thead th')].findIndex((th) => th.dataset.key === 'seed');
    return [...t.querySelectorAll('tbody tr')].map((r) => Number(r.children[col].textContent));
  });
  await page.click('#cases-table th[data-key="seed"]');
  const asc = await seeds();
  assert.deepEqual(asc, [...asc].sort((a, b) => a - b));
  await page.click('#cases-table th[data-key="seed"]');
  const desc = await seeds();
  assert.deepEqual(desc, [...asc].sort((a, b) => b - a));
  assert.ok(await page.$('#cases-table th.desc[data-key="seed"]'));
  // The Parquet download is the sweep's cases table.
  const href = await page.getAttribute('a[download]', 'href');
  const parquet = Buffer.from(await (await fetch(new URL(href, base))).arrayBuffer());
  assert.equal(parquet.subarray(0, 4).toString(), 'PAR1');
  await shot('sweep');
});

test('a Morris sweep\'s page draws the sensitivity panel; a grid sweep\'s has none', async () => {
  // The grid sweep above is no sensitivity study: its panel stays hidden.
  assert.equal(await page.$eval('#sensitivity', (e) => e.hidden), true);
  const r = await fetch(`${base}/api/sweeps`, {
    method: 'POST', headers: { 'Content-Type': 'application/json' }, body: JSON.stringify(MORRIS_SWEEP),
  });
  assert.equal(r.status, 201);
  const { id, case_count } = await r.json();
  assert.equal(case_count, 3 * 3 * 2);
  await waitFor('the Morris sweep to finish', async () => (await (await fetch(`${base}/api/sweeps/${id}`)).json()).finished, 240000, 500);
  await page.goto(`${base}/#/sweeps/${id}`);
  await page.waitForSelector('#sensitivity:not([hidden]) #sens-bars .uplot canvas');
  assert.match(await page.textContent('#sensitivity h2'), /Morris/);
  assert.match(await page.textContent('#sens-summary'), /18 of 18 cases done · 2 replicate\(s\) per point · noise floor \d/);
  // One bar per factor, the floor, and one point per factor in the mu*-sigma plane.
  const legend = await page.$$eval('#sens-bars .u-legend .u-series', (s) => s.map((e) => e.textContent));
  assert.ok(legend.some((t) => /μ\*/.test(t)) && legend.some((t) => /noise floor/.test(t)), `legend ${legend}`);
  await page.waitForSelector('#sens-scatter .uplot canvas');
  const rows = await page.$$eval('#sens-table tbody tr', (r) => r.map((e) => e.textContent));
  assert.equal(rows.length, 2);
  assert.match(rows[0], /base\.bond_factor/);
  // The numbers are the API's.
  const shown = await page.$eval('#sens-metric', (s) => s.value);
  const api = await (await fetch(`${base}/api/sweeps/${id}/sensitivity?metric=metrics.${shown}`)).json();
  // The first metric shown is one that varies, so its indices are defined.
  assert.ok(api.metrics[0].factors.every((f) => f.mu_star.value !== null), JSON.stringify(api.metrics[0]));
  // Each row's effect count is the API's; with two or more effects its mu* has an interval.
  const effects = await page.$$eval('#sens-table tbody td:nth-child(5)', (t) => t.map((e) => Number(e.textContent)));
  assert.deepEqual(effects, api.metrics[0].factors.map((f) => f.effects));
  api.metrics[0].factors.forEach((f, i) => {
    if (f.effects >= 2) assert.match(rows[i], /\[[-\d.e]+, [-\d.e]+\]/, `row ${i}: ${rows[i]}`);
  });
  assert.equal(api.metrics[0].factors.length, 2);
  // Another metric re-reads the API.
  await page.selectOption('#sens-metric', 'microcracks_total');
  await waitFor('the panel to show the new metric', async () => /microcracks_total/.test(await page.textContent('#sens-summary')), 20000);
  await shot('sensitivity');
});

test('a Sobol sweep\'s panel shows ST bars with S1 dots', async () => {
  const spec = { ...MORRIS_SWEEP, name: 'browser test: sobol', mode: 'sobol', n: 4, replicates: 1 };
  delete spec.trajectories;
  const r = await fetch(`${base}/api/sweeps`, { method: 'POST', headers: { 'Content-Type': 'application/json' }, body: JSON.stringify(spec) });
  assert.equal(r.status, 201);
  const { id, case_count } = await r.json();
  assert.equal(case_count, 4 * (2 + 2));
  await waitFor('the Sobol sweep to finish', async () => (await (await fetch(`${base}/api/sweeps/${id}`)).json()).finished, 240000, 500);
  await page.goto(`${base}/#/sweeps/${id}`);
  await page.waitForSelector('#sensitivity:not([hidden]) #sens-bars .uplot canvas');
  assert.match(await page.textContent('#sensitivity h2'), /Sobol/);
  // One replicate: no floor, and the summary says why.
  assert.match(await page.textContent('#sens-summary'), /noise floor – \(needs replicates ≥ 2\)/);
  const heads = await page.$$eval('#sens-table thead th', (t) => t.map((e) => e.textContent));
  assert.ok(heads.some((t) => /^ST/.test(t)) && heads.some((t) => /^S1/.test(t)), `${heads}`);
  // A metric that varies is shown first: its ST is a number for some factor.
  const cells = await page.$$eval('#sens-table tbody td:nth-child(2)', (t) => t.map((e) => e.textContent));
  assert.ok(cells.some((c) => /\d/.test(c)), `ST cells ${cells}`);
  assert.equal(await page.$('#sens-scatter'), null, 'the mu*-sigma plane is Morris\'s');
  await shot('sensitivity-sobol');
});

test('a target sweep\'s page draws the search: points, target line and estimate', async () => {
  // w_final_pct = 25.4 at drying.w_final_pct: every seed stops where it is told, so the
  // root is 25.4 exactly (tests/target.rs runs the same search without the browser).
  const spec = {
    name: 'browser test: target',
    base: { 'sample.length_mm': 6, 'sample.height_mm': 3 },
    mode: 'target',
    vary: { 'drying.w_final_pct': { from: 25, to: 26 } },
    target: { metric: 'metrics.w_final_pct', value: 25.4 },
    replicates: 2, budget: 6, tolerance: 0.05,
  };
  const r = await fetch(`${base}/api/sweeps`, { method: 'POST', headers: { 'Content-Type': 'application/json' }, body: JSON.stringify(spec) });
  assert.equal(r.status, 201);
  const { id } = await r.json();
  await waitFor('the search to converge', async () => (await (await fetch(`${base}/api/sweeps/${id}/target`)).json()).state === 'converged', 240000, 500);
  await page.goto(`${base}/#/sweeps/${id}`);
  await page.waitForSelector('#target:not([hidden]) #target-plot .uplot canvas');
  await waitFor('the summary to say converged', async () => /converged/.test(await page.textContent('#target-summary')), 20000);
  assert.match(await page.textContent('#target-summary'), /metrics\.w_final_pct = 25\.4 at drying\.w_final_pct 25\.4/);
  const legend = await page.$$eval('#target-plot .u-legend .u-series', (s) => s.map((e) => e.textContent));
  assert.ok(legend.some((t) => /target/.test(t)) && legend.some((t) => /estimate/.test(t)), `legend ${legend}`);
  const api = await (await fetch(`${base}/api/sweeps/${id}/target`)).json();
  const rows = await page.$$eval('#target-table tbody tr', (t) => t.length);
  assert.equal(rows, api.points.length);
  // No sensitivity panel on a target sweep.
  assert.equal(await page.$eval('#sensitivity', (e) => e.hidden), true);
  await shot('target');
});

test('the cancel button cancels a sweep', async () => {
  const r = await fetch(`${base}/api/sweeps`, {
    method: 'POST', headers: { 'content-type': 'application/json' },
    body: JSON.stringify({ ...SWEEP, name: 'browser test: to cancel', base: { ...SWEEP.base, 'sample.length_mm': 20, 'drying.w_final_pct': 10 }, replicates: 3 }),
  });
  assert.equal(r.status, 201);
  const { id } = await r.json();
  await page.goto(`${base}/#/sweeps/${id}`);
  await page.click('button.danger:has-text("Cancel sweep")');
  await waitFor('the cancelled cases', async () => /cancelled/.test(await page.textContent('.summary')), 20000);
  const s = await (await fetch(`${base}/api/sweeps/${id}`)).json();
  assert.ok(s.counts.cancelled > 0 && s.finished, JSON.stringify(s.counts));
  await waitFor('the page to show the sweep finished', async () => /finished/.test(await page.textContent('.summary')), 20000);
});

test('a case page shows its pictures, cracks and time series', async () => {
  const c = cases.find((x) => x.status === 'done');
  await page.goto(`${base}/#/cases/${c.id}`);
  await waitFor('the crack and force pictures', async () => (await imagesLoaded('#img-cracks')) && (await imagesLoaded('#img-forces')), 30000);
  await page.waitForSelector('#series-plot .uplot canvas');
  await page.waitForSelector('#scene-json');
  assert.match(await page.textContent('#scene-json'), /particle_radius_mm/);
  await page.waitForSelector('#cracks-table, #no-cracks');
  // Each metric's name carries its line from /api/metrics.
  await page.waitForSelector('#case-metrics dt .what');
  const soil = await page.$$eval('#case-metrics dt', (dts) => dts.map((d) => d.textContent).find((t) => t.startsWith('microcracks_soil_soil')));
  assert.match(soil || '', /broken soil-soil bonds/);
  await shot('case');
  // The slider moves to an earlier snapshot and the pictures follow.
  if (await page.$('#w-slider')) {
    const before = await page.getAttribute('#img-cracks', 'src');
    await page.$eval('#w-slider', (s) => { s.value = '0'; s.dispatchEvent(new Event('input', { bubbles: true })); });
    assert.notEqual(await page.getAttribute('#img-cracks', 'src'), before);
    await waitFor('the earlier snapshot pictures', async () => (await imagesLoaded('#img-cracks')) && (await imagesLoaded('#img-forces')), 30000);
    await page.$eval('#pictures', (e) => e.scrollIntoView());
    await shot('case-first-snapshot', false);
  }
});

test('a bad sweep submitted through the form shows the field error', async () => {
  await page.goto(`${base}/#/submit`);
  await page.fill('#sweep-json', JSON.stringify(BAD_SWEEP, null, 2));
  const before = await (await fetch(`${base}/api/sweeps`)).json();
  await page.click('#submit-sweep');
  await page.waitForSelector('#field-error:not([hidden])');
  const field = await page.getAttribute('#field-error', 'data-field');
  assert.match(field, /length_mm/, `the server names the field: ${field}`);
  const text = await page.textContent('#field-error');
  assert.ok(text.includes(field), text);
  // Beside the line that holds it.
  assert.match(text, /line \d+/);
  assert.ok(await page.$('.editor .gutter .err'));
  const after = await (await fetch(`${base}/api/sweeps`)).json();
  assert.equal(after.length, before.length, 'nothing stored');
  await shot('submit-error');
});

test('a calibration runs from its page; "use these laws" pre-fills the sweep form', async () => {
  await page.goto(`${base}/#/calibrations`);
  // A bad one first: the field is named and nothing is stored.
  const bad = { ...CALIBRATION, targets: { points: [{ w_pct: 16.4, sigma_t_kpa: -1, e_mpa: 3 }] } };
  await page.fill('#calibration-json', JSON.stringify(bad, null, 2));
  await page.click('#submit-calibration');
  await page.waitForSelector('#calibration-error:not([hidden])');
  assert.equal(await page.getAttribute('#calibration-error', 'data-field'), 'targets.points[0].sigma_t_kpa');
  assert.deepEqual(await (await fetch(`${base}/api/calibrations`)).json(), []);

  await page.fill('#calibration-json', JSON.stringify(CALIBRATION, null, 2));
  await page.click('#submit-calibration');
  await page.waitForURL(/#\/calibrations\/\d+$/);
  const id = page.url().match(/(\d+)$/)[1];
  await page.waitForSelector('#calibration-table tbody tr', { timeout: 120000 });
  assert.match(await page.textContent('#calibration h1 + .badge, #calibration .badge'), /done/);
  // One row per target water content; the start laws miss sigma_t by about 80 %.
  assert.equal(await page.$$eval('#calibration-table tbody tr', (r) => r.length), 3);
  const before = await page.textContent('#calibration-table tbody tr:first-child td:nth-child(3)');
  assert.match(before, /\(-[5-9]\d\.\d %\)/, before);
  assert.match(await page.textContent('#calibrated-laws'), /Tn\(w\) = .* N/);
  await waitFor('the Fig. 7 plot', () => imagesLoaded('#calibration-plot'), 10000);
  const laws = JSON.parse(await page.textContent('#laws-json')).laws;
  await shot('calibration');

  // The list shows it done.
  await page.goto(`${base}/#/calibrations`);
  await page.waitForSelector(`tr[data-calibration="${id}"] .badge`);
  assert.match(await page.textContent(`tr[data-calibration="${id}"]`), /done/);

  await page.goto(`${base}/#/calibrations/${id}`);
  await page.click('#use-laws');
  await page.waitForURL(/#\/submit$/);
  const draft = JSON.parse(await page.inputValue('#sweep-json'));
  assert.equal(draft.base['laws.tn.scale'], laws.tn.scale);
  assert.equal(draft.base['laws.ec.offset'], laws.ec.offset);
  // The rest of the draft is kept: the example sweep's own base.
  assert.ok('sample.length_mm' in draft.base, JSON.stringify(draft.base));
  await page.evaluate(() => sessionStorage.removeItem('mudcrack.draft'));
});

test('without server-sent events the list falls back to polling', async () => {
  const p2 = await browser.newPage({ viewport: { width: 1280, height: 600 } });
  try {
    await p2.route('**/api/events*', (r) => r.fulfill({ status: 404, contentType: 'application/json', body: '{"error":"not found","field":"path","reason":"no such route"}' }));
    await p2.goto(`${base}/#/`);
    await p2.waitForSelector('#live.live-polling');
    await p2.waitForSelector(`tr[data-sweep="${sweepId}"] .progress`);
    assert.equal((await p2.textContent(`tr[data-sweep="${sweepId}"] .progress .label`)).trim(), '100 %');
  } finally {
    await p2.close();
  }
});

test('the header says when the data directory is low on space', async () => {
  // Not low here: no note.
  assert.equal(await page.isHidden('#disk'), true);
  // A second service whose floor no disk meets (10^9 MiB): /api/health says degraded.
  const low = mkdtempSync(join(tmpdir(), 'mudcrack-dashboard-low-'));
  const port = await freePort();
  const s2 = spawn(BIN, ['serve', '--data', low, '--bind', `127.0.0.1:${port}`, '--min-free-mib', '1000000000'], {
    cwd: ROOT, env: { ...process.env, RUST_LOG: 'warn' }, stdio: ['ignore', 'ignore', 'ignore'],
  });
  const p2 = await browser.newPage({ viewport: { width: 1280, height: 600 } });
  try {
    await waitFor('the low-disk server to answer', async () => (await fetch(`http://127.0.0.1:${port}/api/health`)).ok, 30000);
    const health = await (await fetch(`http://127.0.0.1:${port}/api/health`)).json();
    assert.equal(health.status, 'degraded');
    await p2.goto(`http://127.0.0.1:${port}/#/`);
    await p2.waitForSelector('#disk:not([hidden])');
    assert.match(await p2.textContent('#disk'), /disk low: [\d.]+ \w*MiB free/);
    assert.match(await p2.getAttribute('#disk', 'title'), /below the floor of 1000000000 MiB/);
  } finally {
    await p2.close();
    s2.kill('SIGKILL');
    rmSync(low, { recursive: true, force: true });
  }
});

test('no script errors in the page', () => {
  assert.deepEqual(pageErrors, []);
});
