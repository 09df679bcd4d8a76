// The mudcrack dashboard: a single page with hash routes, no build step.
//
//   #/              the sweeps, live
//   #/sweeps/ID     one sweep: its cases, a plot of a metric against a varied parameter,
//                   crack-pattern thumbnails, cancel / retry failed / Parquet
//   #/cases/ID      one case: scene, cost, cracks, pictures over its snapshots, time series
//   #/submit        post a sweep
//   #/calibrations  calibrate the bond laws to laboratory laws; #/calibrations/ID one of them
//
// Everything comes from the JSON API under /api (see /api/openapi.json).
'use strict';

// ---------------------------------------------------------------------------------------
// Small helpers

/** Creates an element: h('a', {href: '#/'}, 'text', child, ...). */
function h(tag, attrs, ...children) {
  const el = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (v === undefined || v === null || v === false) continue;
    if (k === 'class') el.className = v;
    else if (k.startsWith('on')) el.addEventListener(k.slice(2), v);
    else if (k === 'dataset') Object.assign(el.dataset, v);
    else el.setAttribute(k, v === true ? '' : v);
  }
  for (const c of children.flat()) {
    if (c === undefined || c === null || c === false) continue;
    el.append(c instanceof Node ? c : document.createTextNode(String(c)));
  }
  return el;
}

/** Replaces el's children, skipping null, undefined and false as h() does. */
function setChildren(el, ...children) {
  el.replaceChildren(...children.flat().filter((c) => c !== null && c !== undefined && c !== false));
}

/** An API error: the server's {error, field, reason} and the HTTP status. */
class ApiError extends Error {
  constructor(status, body) {
    super(body && body.reason ? `${body.error}: ${body.field ? body.field + ': ' : ''}${body.reason}` : `HTTP ${status}`);
    this.status = status;
    this.body = body || {};
  }
}

/** Fetches JSON from the API; throws ApiError on a non-2xx answer. */
async function api(path, opts = {}) {
  const init = { method: opts.method || 'GET', headers: { Accept: 'application/json' } };
  if (opts.body !== undefined) {
    init.body = typeof opts.body === 'string' ? opts.body : JSON.stringify(opts.body);
    init.headers['Content-Type'] = 'application/json';
  }
  const token = localStorage.getItem('mudcrack.token');
  if (token) init.headers.Authorization = `Bearer ${token}`;
  const res = await fetch(path, init);
  const text = await res.text();
  let body = null;
  try { body = text ? JSON.parse(text) : null; } catch { body = { error: 'bad answer', field: '', reason: text.slice(0, 200) }; }
  // Off loopback, mutating routes need MUDCRACK_TOKEN: asked for once, kept in this browser.
  if (res.status === 401 && !opts.retried) {
    const t = window.prompt('This server needs its bearer token (MUDCRACK_TOKEN):');
    if (t) {
      localStorage.setItem('mudcrack.token', t.trim());
      return api(path, { ...opts, retried: true });
    }
  }
  if (!res.ok) throw new ApiError(res.status, body);
  return body;
}

const STATUSES = ['queued', 'running', 'done', 'failed', 'cancelled'];

function fmtNum(v, digits = 3) {
  if (v === null || v === undefined || v === '') return '–';
  if (typeof v !== 'number') return String(v);
  if (!Number.isFinite(v)) return String(v);
  if (Number.isInteger(v)) return String(v);
  const a = Math.abs(v);
  if (a !== 0 && (a < 1e-3 || a >= 1e6)) return v.toExponential(2);
  return String(Number(v.toPrecision(digits)));
}

function fmtDuration(s) {
  if (s === null || s === undefined || !Number.isFinite(s)) return '–';
  s = Math.round(s);
  if (s < 60) return `${s} s`;
  if (s < 3600) return `${Math.floor(s / 60)} min ${s % 60} s`;
  return `${Math.floor(s / 3600)} h ${Math.floor((s % 3600) / 60)} min`;
}

function fmtTime(unix) {
  if (!unix) return '–';
  return new Date(unix * 1000).toLocaleString();
}

function statusBadge(status) {
  return h('span', { class: `badge st-${status}` }, status);
}

function countsBadges(counts) {
  return h('span', { class: 'counts' },
    STATUSES.filter((s) => counts && counts[s] > 0).map((s) => h('span', { class: `badge st-${s}`, title: s }, `${counts[s]} ${s}`)));
}

function progressBar(p, label) {
  // Floored: 100 % only when everything has finished, not when the last case is nearly done.
  const pct = Math.floor(Math.max(0, Math.min(1, p || 0)) * 100 + 1e-9);
  return h('div', { class: 'progress', role: 'progressbar', 'aria-valuenow': pct, 'aria-valuemin': 0, 'aria-valuemax': 100 },
    h('div', { class: 'bar', style: `width:${pct}%` }),
    h('span', { class: 'label' }, label || `${pct} %`));
}

function errorBox(e) {
  return h('div', { class: 'error' }, e instanceof ApiError ? e.message : `Error: ${e.message || e}`);
}

/** Calls fn at most once per `ms`, the last call always landing. */
function throttle(fn, ms) {
  let timer = null, pending = false, last = 0;
  return function run() {
    const now = Date.now();
    if (timer) { pending = true; return; }
    const wait = Math.max(0, last + ms - now);
    timer = setTimeout(async () => {
      last = Date.now();
      try { await fn(); } finally {
        timer = null;
        if (pending) { pending = false; run(); }
      }
    }, wait);
  };
}

/** The numbers of a JSON object, flattened to dotted keys ({a: {b: 1}} -> {'a.b': 1}). */
function flatNumbers(obj, prefix = '', out = {}) {
  if (!obj || typeof obj !== 'object') return out;
  for (const [k, v] of Object.entries(obj)) {
    const key = prefix ? `${prefix}.${k}` : k;
    if (typeof v === 'number') out[key] = v;
    else if (v && typeof v === 'object' && !Array.isArray(v)) flatNumbers(v, key, out);
  }
  return out;
}

/** A case's wall time, s: the engine's cost, else finished - started. */
function wallTime(c) {
  if (c.cost && typeof c.cost.wall_seconds === 'number') return c.cost.wall_seconds;
  if (c.started_at && c.finished_at) return c.finished_at - c.started_at;
  return null;
}

/** One line on each metric, by name, from /api/metrics (the service's one table of them). */
const metricLines = {
  map: new Map(),
  ready: null,
  load() {
    if (!this.ready) {
      this.ready = api('/api/metrics')
        .then((list) => { this.map = new Map(list.map((m) => [m.name, m.description])); })
        .catch(() => { /* names alone, then */ });
    }
    return this.ready;
  },
  of(name) { return this.map.get(name) || ''; },
};

/** The metrics a person looks at first, in this order, when the case has them. */
const MAIN_METRICS = [
  'main_cracks', 'mean_width_mm', 'max_width_mm', 'first_microcrack_w_pct',
  'first_main_crack_w_pct', 'second_main_crack_w_pct', 'microcracks_soil_soil', 'microcracks_total',
  'edge_curling_mm', 'volumetric_strain', 'sigma_t_kpa', 'e_mpa',
];

/** The metrics of the cases table, when the cases have them. */
const TABLE_METRICS = ['main_cracks', 'mean_width_mm', 'first_microcrack_w_pct', 'first_main_crack_w_pct', 'microcracks_soil_soil', 'microcracks_total', 'edge_curling_mm', 'sigma_t_kpa', 'e_mpa'];

/** A dotted_snake label that may wrap after its dots and underscores. */
function breakable(label) {
  return String(label).split(/(?<=[._])/).flatMap((part, i) => (i ? [h('wbr'), part] : [part]));
}

// ---------------------------------------------------------------------------------------
// Live updates: server-sent events from /api/events, or polling when they are not there.

const live = {
  listeners: new Set(),
  source: null,
  pollTimer: null,
  mode: 'starting',

  start() {
    if (!('EventSource' in window)) return this.poll('no EventSource in this browser');
    let opened = false;
    const es = new EventSource('/api/events');
    this.source = es;
    es.onopen = () => {
      opened = true;
      if (this.pollTimer) { clearInterval(this.pollTimer); this.pollTimer = null; }
      this.setMode('sse');
      this.emit(null); // catch up on what happened while disconnected
    };
    const onEvent = (ev) => this.emit(ev);
    es.onmessage = onEvent;
    for (const name of ['sweep', 'case', 'progress', 'sweep_progress', 'case_progress', 'status']) {
      es.addEventListener(name, onEvent);
    }
    es.onerror = () => {
      // Not there (404, no SSE) or closed for good: poll.
      if (!opened || es.readyState === EventSource.CLOSED) {
        es.close();
        this.source = null;
        this.poll('no server-sent events');
      } else {
        // The browser reconnects by itself; meanwhile, poll.
        this.poll('reconnecting to /api/events');
        this.setMode('reconnecting');
      }
    };
    // A safety net: even with events, refresh now and then.
    setInterval(() => this.emit(null), 15000);
  },

  poll(why) {
    if (this.pollTimer) return;
    this.setMode('polling', why);
    this.pollTimer = setInterval(() => this.emit(null), 2000);
  },

  setMode(mode, why) {
    this.mode = mode;
    const el = document.getElementById('live');
    if (!el) return;
    el.className = `live live-${mode}`;
    el.textContent = { sse: '● live', polling: '● polling every 2 s', reconnecting: '● reconnecting' }[mode] || mode;
    el.title = mode === 'sse' ? 'updates pushed by the server (/api/events)' : (why || '');
  },

  emit(ev) {
    let data = null;
    if (ev && ev.data) { try { data = JSON.parse(ev.data); } catch { data = ev.data; } }
    for (const fn of this.listeners) fn(data, ev);
  },

  /** Calls fn on every update; returns the unsubscribe function. */
  subscribe(fn) {
    this.listeners.add(fn);
    return () => this.listeners.delete(fn);
  },
};

// ---------------------------------------------------------------------------------------
// Routing

const routes = [
  [/^#?\/?$/, sweepsPage, 'sweeps'],
  [/^#\/sweeps\/(\d+)$/, sweepPage, 'sweeps'],
  [/^#\/cases\/(\d+)$/, casePage, 'sweeps'],
  [/^#\/submit$/, submitPage, 'submit'],
  [/^#\/calibrations$/, calibrationsPage, 'calibrations'],
  [/^#\/calibrations\/(\d+)$/, calibrationPage, 'calibrations'],
];

let dispose = null;

function route() {
  if (dispose) { try { dispose(); } catch (e) { console.error(e); } dispose = null; }
  for (const f of document.querySelectorAll('.flash')) f.remove();
  const root = document.getElementById('app');
  setChildren(root);
  const hash = location.hash || '#/';
  for (const [re, page, nav] of routes) {
    const m = hash.match(re);
    if (m) {
      for (const a of document.querySelectorAll('[data-nav]')) a.classList.toggle('active', a.dataset.nav === nav);
      dispose = page(root, ...m.slice(1)) || null;
      return;
    }
  }
  root.append(h('h1', {}, 'Not found'), h('p', {}, h('a', { href: '#/' }, 'Back to the sweeps')));
}

// ---------------------------------------------------------------------------------------
// #/ : the sweeps

function sweepsPage(root) {
  document.title = 'Sweeps · mudcrack';
  const body = h('tbody');
  const status = h('p', { class: 'muted' }, 'Loading…');
  root.append(
    h('div', { class: 'title-row' }, h('h1', {}, 'Sweeps'), h('a', { class: 'button', href: '#/submit' }, 'Submit a sweep')),
    status,
    h('table', { class: 'grid sweeps' },
      h('thead', {}, h('tr', {}, ['#', 'Name', 'Cases', 'Status', 'Progress', 'ETA', 'Submitted'].map((t) => h('th', { class: ['#', 'Cases', 'ETA'].includes(t) ? 'num' : '' }, t)))),
      body));

  let alive = true;
  const sweeps = new Map(); // id -> the sweep as last shown

  const render = () => {
    const full = [...sweeps.values()].sort((a, b) => b.id - a.id);
    status.textContent = full.length ? '' : 'No sweeps yet. Submit one.';
    setChildren(body, ...full.map((s) => h('tr', { dataset: { sweep: s.id } },
      h('td', { class: 'num' }, s.id),
      h('td', {}, h('a', { href: `#/sweeps/${s.id}` }, s.name || `sweep ${s.id}`),
        s.varied && s.varied.length ? h('div', { class: 'muted small' }, 'varies ', s.varied.join(', ')) : null),
      h('td', { class: 'num' }, s.case_count),
      h('td', {}, countsBadges(s.counts)),
      h('td', { class: 'progress-cell' }, progressBar(s.progress)),
      h('td', { class: 'num' }, s.finished ? 'finished' : (s.eta_seconds === null || s.eta_seconds === undefined ? 'estimating…' : fmtDuration(s.eta_seconds))),
      h('td', { class: 'small' }, fmtTime(s.created_at)))));
  };

  const refresh = async () => {
    try {
      const list = await api('/api/sweeps');
      // The list may lack counts and progress: ask each sweep for them.
      const full = await Promise.all(list.map((s) => (s.counts && 'progress' in s ? s : api(`/api/sweeps/${s.id}`).catch(() => s))));
      if (!alive) return;
      sweeps.clear();
      for (const s of full) sweeps.set(s.id, s);
      render();
    } catch (e) {
      if (alive) setChildren(status, errorBox(e));
    }
  };

  // A `sweep` event carries the counts and progress: shown at once; its ETA (not in the
  // event) is fetched now and then. Anything else (a new sweep, a poll tick): reload all.
  const etaDue = new Set();
  const fetchEtas = throttle(async () => {
    const ids = [...etaDue];
    etaDue.clear();
    await Promise.all(ids.map(async (id) => {
      try { const s = await api(`/api/sweeps/${id}`); if (alive) sweeps.set(id, s); } catch { /* next time */ }
    }));
    if (alive) render();
  }, 2000);
  const refreshAll = throttle(refresh, 500);
  const onUpdate = (data, ev) => {
    if (ev && ev.type === 'case') return; // its sweep's event follows
    if (ev && ev.type === 'sweep' && data && sweeps.has(data.id)) {
      Object.assign(sweeps.get(data.id), data);
      render();
      etaDue.add(data.id);
      fetchEtas();
      return;
    }
    refreshAll();
  };
  refresh();
  const unsub = live.subscribe(onUpdate);
  return () => { alive = false; unsub(); };
}

// ---------------------------------------------------------------------------------------
// #/sweeps/ID : one sweep

function sweepPage(root, id) {
  document.title = `Sweep ${id} · mudcrack`;
  const state = { sweep: null, cases: [], sortKey: 'index', sortDir: 1, metric: null, param: null, thumbKey: '' };
  const head = h('div');
  const plotBox = h('div', { class: 'plot', id: 'sweep-plot' });
  const plotControls = h('div', { class: 'controls' });
  const tableBox = h('div', { class: 'table-wrap' });
  const thumbs = h('div', { class: 'thumbs', id: 'thumbs' });
  // Shown once the API says this is a morris or sobol sweep.
  const sensBox = h('section', { id: 'sensitivity', hidden: true });
  // Shown once the API says this is a target sweep.
  const targetBox = h('section', { id: 'target', hidden: true });
  root.append(
    h('p', { class: 'crumbs' }, h('a', { href: '#/' }, 'Sweeps'), ' / ', `sweep ${id}`),
    head,
    sensBox,
    targetBox,
    h('section', {}, h('h2', {}, 'Metric against parameter'), plotControls, plotBox,
      h('p', { class: 'muted small' }, 'Points: the mean over replicates (seeds) of a parameter point; band: their min–max spread.')),
    h('section', {}, h('h2', {}, 'Final crack patterns'), h('p', { class: 'muted small' }, 'In parameter order, as the paper’s Figs. 14–19.'), thumbs),
    h('section', {}, h('h2', {}, 'Cases'), tableBox));

  let plot = null;
  let alive = true;
  const sens = sensitivityPanel(sensBox, id);
  const target = targetPanel(targetBox, id);

  const refresh = async () => {
    try {
      const [sweep, cases] = await Promise.all([api(`/api/sweeps/${id}`), api(`/api/sweeps/${id}/cases`)]);
      if (!alive) return;
      state.sweep = sweep;
      state.cases = cases;
      renderHead();
      renderTable();
      renderThumbs();
      renderPlot();
      // Only a sensitivity design has indices: a grid sweep's page asks for none.
      if (sweep.mode === 'morris' || sweep.mode === 'sobol') sens.refresh(metricKeys(), metricVaries);
      if (sweep.mode === 'target') target.refresh();
    } catch (e) {
      if (alive) setChildren(head, errorBox(e));
    }
  };

  const action = async (btn, path, what) => {
    btn.disabled = true;
    try {
      const r = await api(path, { method: 'POST' });
      flash(what(r));
      refresh();
    } catch (e) {
      flash(e.message, true);
    } finally {
      btn.disabled = false;
    }
  };

  function renderHead() {
    const s = state.sweep;
    const c = s.counts || {};
    const cancel = h('button', { class: 'danger', disabled: s.finished, onclick: (ev) => action(ev.target, `/api/sweeps/${id}/cancel`, (r) => `Cancelled ${r.cancelled} case(s).`) }, 'Cancel sweep');
    const retry = h('button', { disabled: !(c.failed > 0), onclick: (ev) => action(ev.target, `/api/sweeps/${id}/retry-failed`, (r) => `Re-queued ${r.requeued} failed case(s).`) }, `Retry failed (${c.failed || 0})`);
    setChildren(head, 
      h('div', { class: 'title-row' }, h('h1', {}, s.name || `Sweep ${id}`),
        h('div', { class: 'actions' }, cancel, retry,
          h('a', { class: 'button', href: `/api/sweeps/${id}/results.parquet`, download: `sweep-${id}-results.parquet` }, 'Download Parquet'))),
      h('div', { class: 'summary' },
        h('div', {}, h('span', { class: 'muted' }, 'Cases '), s.case_count, ' ', countsBadges(c)),
        h('div', { class: 'wide' }, progressBar(s.progress)),
        h('div', {}, h('span', { class: 'muted' }, 'ETA '), s.finished ? 'finished' : fmtDuration(s.eta_seconds)),
        h('div', {}, h('span', { class: 'muted' }, 'Varies '), (s.varied || []).join(', ') || '–')));
  }

  function metricKeys() {
    const keys = new Set();
    for (const c of state.cases) for (const k of Object.keys(flatNumbers(c.metrics))) keys.add(k);
    const main = MAIN_METRICS.filter((k) => keys.has(k));
    return [...main, ...[...keys].filter((k) => !main.includes(k)).sort()];
  }

  /** Whether the done cases disagree on metric `k`. */
  function metricVaries(k) {
    return new Set(state.cases.map((c) => flatNumbers(c.metrics)[k]).filter((v) => typeof v === 'number')).size > 1;
  }

  function columns() {
    const varied = state.sweep.varied || [];
    let metrics = metricKeys().filter((k) => TABLE_METRICS.includes(k));
    if (metrics.includes('microcracks_soil_soil')) metrics = metrics.filter((k) => k !== 'microcracks_total');
    metrics = metrics.slice(0, 5);
    return [
      { key: 'id', label: 'Case', get: (c) => c.id, cell: (c) => h('a', { href: `#/cases/${c.id}` }, c.id) },
      ...varied.map((p) => ({ key: `p:${p}`, label: p, get: (c) => c.params ? c.params[p] : null, num: true })),
      { key: 'replicate', label: 'rep.', get: (c) => c.replicate, num: true },
      { key: 'seed', label: 'Seed', get: (c) => c.seed, num: true },
      { key: 'status', label: 'Status', get: (c) => c.status, cell: (c) => h('span', {}, statusBadge(c.status),
        c.status === 'running' ? ` ${Math.round((c.progress || 0) * 100)} %` : null,
        c.reused_from ? h('span', { class: 'muted small', title: `result reused from case ${c.reused_from}` }, ' ♻') : null) },
      ...metrics.map((m) => ({ key: `m:${m}`, label: m, get: (c) => (c.metrics ? c.metrics[m] : null), num: true })),
      { key: 'wall', label: 'Wall time', get: wallTime, cell: (c) => fmtDuration(wallTime(c)), num: true },
    ];
  }

  function renderTable() {
    const cols = columns();
    const col = cols.find((c) => c.key === state.sortKey);
    const get = col ? col.get : (c) => c.index;
    const rows = [...state.cases].sort((a, b) => {
      const x = get(a), y = get(b);
      if (x === y) return a.index - b.index;
      if (x === null || x === undefined) return 1;
      if (y === null || y === undefined) return -1;
      return (x < y ? -1 : 1) * state.sortDir;
    });
    const th = (c) => h('th', {
      class: `sortable${c.num ? ' num' : ''}${state.sortKey === c.key ? (state.sortDir > 0 ? ' asc' : ' desc') : ''}`,
      title: c.key.startsWith('m:') && metricLines.of(c.label) ? `${metricLines.of(c.label)} (click to sort)` : 'sort',
      dataset: { key: c.key },
      onclick: () => {
        if (state.sortKey === c.key) state.sortDir = -state.sortDir; else { state.sortKey = c.key; state.sortDir = 1; }
        renderTable();
      },
    }, breakable(c.label));
    setChildren(tableBox, h('table', { class: 'grid cases', id: 'cases-table' },
      h('thead', {}, h('tr', {}, cols.map(th))),
      h('tbody', {}, rows.map((r) => h('tr', { class: `row-${r.status}` },
        cols.map((c) => h('td', { class: c.num ? 'num' : '' }, c.cell ? c.cell(r) : fmtNum(c.get(r)))))))));
  }

  /** The cases in parameter order: by each varied parameter in turn, then replicate. */
  function inParamOrder() {
    const varied = state.sweep.varied || [];
    return [...state.cases].sort((a, b) => {
      for (const p of varied) {
        const x = a.params[p], y = b.params[p];
        if (x !== y) return x < y ? -1 : 1;
      }
      return a.replicate - b.replicate || a.index - b.index;
    });
  }

  function renderThumbs() {
    const ordered = inParamOrder();
    // Rebuild only when a case's status changes, so images are not fetched again.
    const key = ordered.map((c) => `${c.id}:${c.status}`).join(',');
    if (key === state.thumbKey) return;
    state.thumbKey = key;
    const varied = state.sweep.varied || [];
    setChildren(thumbs, ...ordered.map((c) => {
      const caption = h('figcaption', {},
        varied.map((p) => h('div', {}, h('span', { class: 'muted' }, `${p} = `), fmtNum(c.params[p]))),
        h('div', { class: 'muted small' }, `seed ${c.seed} · case ${c.id}`));
      const pic = c.status === 'done'
        ? h('img', { src: `/api/cases/${c.id}/image.png?kind=cracks`, alt: `final crack pattern of case ${c.id}`, onerror: (ev) => ev.target.replaceWith(h('div', { class: 'noimg' }, 'no picture')) })
        : h('div', { class: 'noimg' }, statusBadge(c.status));
      return h('figure', { class: 'thumb' }, h('a', { href: `#/cases/${c.id}` }, pic), caption);
    }));
  }

  function renderPlot() {
    const varied = state.sweep.varied || [];
    const metrics = metricKeys();
    if (!state.param || !varied.includes(state.param)) state.param = varied[0] || null;
    if (!state.metric || !metrics.includes(state.metric)) {
      // The first main metric that differs between cases (a flat line says little).
      state.metric = metrics.find(metricVaries) || metrics[0] || null;
    }
    const select = (opts, value, onchange, id) => h('select', { id, onchange: (ev) => onchange(ev.target.value) },
      opts.map((o) => h('option', { value: o, selected: o === value }, o)));
    setChildren(plotControls, 
      h('label', {}, 'Metric ', select(metrics, state.metric, (v) => { state.metric = v; renderPlot(); }, 'plot-metric')),
      h('label', {}, ' against ', select(varied, state.param, (v) => { state.param = v; renderPlot(); }, 'plot-param')));
    if (!state.metric || !state.param) {
      setChildren(plotBox, h('p', { class: 'muted' }, state.param ? 'No finished case yet: nothing to plot.' : 'This sweep varies nothing.'));
      if (plot) { plot.destroy(); plot = null; }
      return;
    }
    const { data, series, bands } = sweepPlotData(state.cases, varied, state.param, state.metric);
    if (plot) { plot.destroy(); plot = null; }
    setChildren(plotBox);
    const width = Math.max(320, Math.min(1100, plotBox.clientWidth || 800));
    plot = new uPlot({
      width, height: 320,
      scales: { x: { time: false } },
      axes: [{ label: state.param }, { label: state.metric, size: 70 }],
      legend: { live: true },
      series, bands,
    }, data, plotBox);
  }

  refresh();
  const unsub = live.subscribe(throttle(refresh, 1000));
  return () => { alive = false; unsub(); if (plot) plot.destroy(); sens.destroy(); target.destroy(); };
}

// ---------------------------------------------------------------------------------------
// The search of a target sweep (GET /api/sweeps/ID/target)

const TARGET_STATES = {
  running: 'running', converged: 'converged', not_bracketed: 'not bracketed',
  not_monotone: 'not monotone', budget_spent: 'budget spent', cancelled: 'cancelled',
};

/**
 * Draws into `box` the search: the metric's seed mean against the factor at every point
 * run, with its 95 % interval, the target line and the estimate with its interval (on the
 * target line), then the state, the notes and a table of the points.
 */
function targetPanel(box, id) {
  const state = { busy: false, again: false, plot: null };
  const destroy = () => { if (state.plot) { state.plot.destroy(); state.plot = null; } };

  async function refresh() {
    if (state.busy) { state.again = true; return; }
    state.busy = true;
    try {
      render(await api(`/api/sweeps/${id}/target`));
    } catch (e) {
      box.hidden = false;
      setChildren(box, h('h2', {}, 'Target search'), errorBox(e));
    } finally {
      state.busy = false;
    }
    if (state.again) { state.again = false; refresh(); }
  }

  function render(t) {
    destroy();
    box.hidden = false;
    const est = t.estimate;
    const summary = h('p', { id: 'target-summary' },
      h('strong', {}, TARGET_STATES[t.state] || t.state), ' · ',
      `${t.metric} = ${fmtNum(t.target)} at ${t.factor} `,
      est ? h('strong', {}, `${fmtNum(est.value, 4)} [${fmtNum(est.ci[0], 4)}, ${fmtNum(est.ci[1], 4)}]`) : '–',
      ` · ${t.points.length} of ${t.budget} points · tolerance ${fmtNum(t.tolerance)}`,
      t.open_cases ? ` · ${t.open_cases} case(s) to finish` : '');
    const notes = t.notes.length ? h('ul', { class: 'muted small', id: 'target-notes' }, t.notes.map((n) => h('li', {}, n))) : null;
    const plotBox = h('div', { class: 'plot', id: 'target-plot' });
    const rows = [...t.points].sort((a, b) => a.value - b.value);
    const table = h('table', { class: 'grid', id: 'target-table' },
      h('thead', {}, h('tr', {}, h('th', {}, 'point'), h('th', { class: 'num' }, t.factor),
        h('th', { class: 'num' }, 'mean [95 %]'), h('th', { class: 'num' }, 'with a value'),
        h('th', { class: 'num' }, 'undefined'), h('th', { class: 'num' }, 'failed'), h('th', {}, 'cases'))),
      h('tbody', {}, rows.map((p) => h('tr', {}, h('td', {}, p.point), h('td', { class: 'num' }, fmtNum(p.value, 4)),
        h('td', { class: 'num' }, p.mean === null ? '–' : `${fmtNum(p.mean)}${p.ci ? ` [${fmtNum(p.ci[0])}, ${fmtNum(p.ci[1])}]` : ''}`),
        h('td', { class: 'num' }, p.defined), h('td', { class: 'num' }, p.undefined), h('td', { class: 'num' }, p.failed),
        h('td', {}, p.cases.flatMap((c, i) => [i ? ' ' : '', h('a', { href: `#/cases/${c}` }, String(c))]))))));
    setChildren(box, h('h2', {}, 'Target search'), summary, notes, plotBox,
      h('p', { class: 'muted small' }, 'Points: the seed mean at each value run, whiskers its 95 % interval; dashed: the target; on it, the estimate and its 95 % interval.'),
      table);
    const xs = [...new Set([...rows.map((p) => p.value), ...(est ? [est.value, est.ci[0], est.ci[1]] : [])])].sort((a, b) => a - b);
    if (!xs.length) return;
    const at = (x) => rows.find((p) => p.value === x);
    const col = (f) => xs.map((x) => { const p = at(x); return p ? f(p) : null; });
    const onRoot = (x) => (est && x >= est.ci[0] && x <= est.ci[1] ? t.target : null);
    const data = [xs, col((p) => p.mean), col((p) => (p.ci ? p.ci[0] : null)), col((p) => (p.ci ? p.ci[1] : null)),
      xs.map(() => t.target), xs.map(onRoot)];
    const width = Math.max(320, Math.min(1100, box.clientWidth || 800));
    state.plot = new uPlot({
      width, height: 300,
      scales: { x: { time: false, distr: t.log ? 3 : 1 } },
      axes: [{ label: t.factor }, { label: t.metric, size: 70 }],
      series: [{},
        { label: 'mean', stroke: '#1f77b4', width: 0, points: { size: 8 } },
        { label: 'low 95 %', stroke: '#1f77b4', dash: [2, 3], width: 1, points: { size: 4 }, spanGaps: true },
        { label: 'high 95 %', stroke: '#1f77b4', dash: [2, 3], width: 1, points: { size: 4 }, spanGaps: true },
        { label: 'target', stroke: '#888', dash: [6, 4], width: 1, points: { show: false } },
        { label: 'estimate [95 %]', stroke: '#d62728', width: 3, points: { size: 6 }, spanGaps: false }],
    }, data, plotBox);
  }

  return { refresh, destroy };
}

// ---------------------------------------------------------------------------------------
// The sensitivity panel of a morris or sobol sweep (GET /api/sweeps/ID/sensitivity)

/**
 * Draws into `box` the indices of one metric: a bar chart with 95 % bootstrap whiskers and
 * the noise floor (mu* for Morris, ST with S1 as dots for Sobol), for Morris the
 * mu*-sigma scatter, and a table. `refresh(metricNames)` re-reads the API; a sweep that is
 * not a sensitivity study (409) hides the panel for good.
 */
function sensitivityPanel(box, id) {
  // `again`: a refresh asked for while one was in flight, run when it ends (the last event
  // of a sweep, or a new metric, must not be lost).
  const state = { off: false, metric: null, busy: false, again: null };
  const plots = [];
  const clearPlots = () => { while (plots.length) plots.pop().destroy(); };

  async function refresh(metricNames, varies) {
    if (state.off) return;
    if (state.busy) { state.again = [metricNames, varies]; return; }
    if (!state.metric || !metricNames.includes(state.metric)) {
      // The first main metric that differs between cases: a constant one has no variance
      // to share out, and its indices are undefined.
      state.metric = metricNames.find(varies) || metricNames[0] || 'main_cracks';
    }
    state.busy = true;
    let r = null, failure = null;
    try {
      r = await api(`/api/sweeps/${id}/sensitivity?metric=${encodeURIComponent(`metrics.${state.metric}`)}`);
    } catch (e) {
      // Not a sensitivity study: no panel, for good.
      if ((e.status === 409 && e.body.field === 'mode') || e.status === 404) { state.off = true; box.hidden = true; return; }
      // No done case has the metric yet (422): the panel says so; anything else is shown.
      if (e.status !== 422) failure = e;
    } finally {
      state.busy = false;
    }
    box.hidden = false;
    if (failure) setChildren(box, h('h2', {}, 'Sensitivity'), errorBox(failure));
    else render(r, metricNames, varies);
    if (state.again) { const [m, v] = state.again; state.again = null; refresh(m, v); }
  }

  function render(r, metricNames, varies) {
    clearPlots();
    const select = h('select', { id: 'sens-metric', onchange: (ev) => { state.metric = ev.target.value; refresh(metricNames, varies); } },
      metricNames.map((m) => h('option', { value: m, selected: m === state.metric }, m)));
    const title = r ? `Sensitivity (${r.mode === 'morris' ? 'Morris' : 'Sobol'})` : 'Sensitivity';
    const m = r && r.metrics[0];
    if (!m || !r.cases_done) {
      setChildren(box, h('h2', {}, title), h('div', { class: 'controls' }, h('label', {}, 'Metric ', select)),
        h('p', { class: 'muted' }, 'No finished case with this metric yet.'));
      return;
    }
    const morris = r.mode === 'morris';
    const floor = m.noise_floor;
    const bars = h('div', { class: 'plot', id: 'sens-bars' });
    const scatter = morris ? h('div', { class: 'plot', id: 'sens-scatter' }) : null;
    const est = (e) => (e && e.value !== null ? `${fmtNum(e.value)}${e.ci ? ` [${fmtNum(e.ci[0])}, ${fmtNum(e.ci[1])}]` : ''}` : '–');
    const cols = morris ? [['mu_star', 'μ*'], ['mu', 'μ'], ['sigma', 'σ']] : [['st', 'ST'], ['s1', 'S1']];
    const table = h('table', { class: 'grid', id: 'sens-table' },
      h('thead', {}, h('tr', {}, h('th', {}, 'factor'), cols.map(([, l]) => h('th', { class: 'num' }, `${l} [95 %]`)),
        h('th', { class: 'num' }, morris ? 'effects' : 'rows'), h('th', {}, 'above noise'))),
      h('tbody', {}, m.factors.map((ix) => {
        const above = ix.above_noise === null ? '–' : (ix.above_noise ? 'yes' : 'no');
        return h('tr', { class: ix.above_noise === false ? 'within-noise' : '' }, h('td', {}, ix.factor),
          cols.map(([k]) => h('td', { class: 'num' }, est(ix[k]))),
          h('td', { class: 'num' }, morris ? ix.effects : ix.rows), h('td', {}, above));
      })));
    setChildren(box, h('h2', {}, title),
      h('div', { class: 'controls' }, h('label', {}, 'Metric ', select)),
      h('p', { class: 'muted small', id: 'sens-summary' },
        `${m.metric}: ${r.cases_done} of ${r.cases} cases done · ${r.replicates} replicate(s) per point · noise floor `,
        floor === null ? '– (needs replicates ≥ 2)' : fmtNum(floor),
        morris ? ' (the μ* of a factor without effect, from the seeds’ scatter)' : ' (the ST of a factor without effect)',
        '. Whiskers: 95 % bootstrap intervals; a factor whose interval reaches the floor is within noise.'),
      bars, scatter, table);
    plots.push(indexBars(bars, r.factors, morris ? [['μ*', m.factors.map((f) => f.mu_star)]] : [['ST', m.factors.map((f) => f.st)], ['S1', m.factors.map((f) => f.s1)]], floor, r.metrics[0].metric));
    if (morris) plots.push(muSigmaScatter(scatter, r.factors, m.factors));
  }

  return { refresh, destroy: clearPlots };
}

/** A short label of a dotted factor name: its last part. */
function shortName(name) {
  return name.split('.').pop();
}

/**
 * Bars of the first index, dots of a second (Sobol's S1), whiskers of both, and the noise
 * floor as a dashed line, one x position per factor.
 */
function indexBars(box, factors, indices, floor, metric) {
  const xs = factors.map((_, i) => i);
  const data = [xs, ...indices.map(([, es]) => es.map((e) => (e && e.value !== null ? e.value : null)))];
  const series = [{ label: 'factor', value: (u, v) => (v === null ? '' : factors[v]) }];
  indices.forEach(([label], k) => series.push(k === 0
    ? { label, stroke: PALETTE[0], fill: hexAlpha(PALETTE[0], 0.35), paths: uPlot.paths.bars({ size: [0.6, 80] }), points: { show: false }, value: (u, v) => fmtNum(v) }
    : { label, stroke: PALETTE[1], width: 0, paths: () => null, points: { show: true, size: 9, fill: PALETTE[1] }, value: (u, v) => fmtNum(v) }));
  if (floor !== null) {
    data.push(xs.map(() => floor));
    series.push({ label: 'noise floor', stroke: '#b22222', dash: [6, 4], width: 1.5, points: { show: false }, value: (u, v) => fmtNum(v) });
  }
  const values = indices.flatMap(([, es]) => es.flatMap((e) => (e ? [e.value, ...(e.ci || [])] : []))).filter((v) => typeof v === 'number');
  if (floor !== null) values.push(floor);
  const lo = Math.min(0, ...values), hi = Math.max(0, ...values);
  const pad = (hi - lo) * 0.08 || 1;
  const whiskers = (u) => {
    const ctx = u.ctx;
    ctx.save();
    indices.forEach(([, es], k) => {
      ctx.strokeStyle = k === 0 ? '#0d3d66' : PALETTE[1];
      ctx.lineWidth = 1.5 * devicePixelRatio;
      es.forEach((e, i) => {
        if (!e || !e.ci || e.ci[0] === null || e.ci[1] === null) return;
        const x = u.valToPos(i, 'x', true) + (k === 0 ? 0 : 8 * devicePixelRatio);
        const [y0, y1] = [u.valToPos(e.ci[0], 'y', true), u.valToPos(e.ci[1], 'y', true)];
        const cap = 5 * devicePixelRatio;
        ctx.beginPath();
        ctx.moveTo(x, y0); ctx.lineTo(x, y1);
        ctx.moveTo(x - cap, y0); ctx.lineTo(x + cap, y0);
        ctx.moveTo(x - cap, y1); ctx.lineTo(x + cap, y1);
        ctx.stroke();
      });
    });
    ctx.restore();
  };
  const width = Math.max(320, Math.min(1100, box.clientWidth || 800));
  return new uPlot({
    width, height: 300,
    scales: { x: { time: false, range: () => [-0.5, factors.length - 0.5] }, y: { range: () => [lo - (lo < 0 ? pad : 0), hi + pad] } },
    axes: [
      { label: 'factor', splits: () => xs, values: (u, ticks) => ticks.map((t) => (Number.isInteger(t) && factors[t] ? shortName(factors[t]) : '')) },
      { label: `index of ${metric}`, size: 70 },
    ],
    series,
    hooks: { draw: [whiskers] },
  }, data, box);
}

/** Morris's mu*-sigma plane: one point per factor (sigma high against mu*: interactions or
 * a non-linear effect; both low: no influence). */
function muSigmaScatter(box, factors, ix) {
  const pts = factors.map((f, i) => [ix[i].mu_star.value, ix[i].sigma.value, i]).filter(([x, y]) => x !== null && y !== null);
  pts.sort((a, b) => a[0] - b[0]);
  const xs = pts.map((p) => p[0]);
  const data = [xs];
  const series = [{ label: 'μ*', value: (u, v) => fmtNum(v) }];
  factors.forEach((f, i) => {
    data.push(pts.map((p) => (p[2] === i ? p[1] : null)));
    const color = PALETTE[i % PALETTE.length];
    series.push({ label: shortName(f), stroke: color, paths: () => null, points: { show: true, size: 10, fill: color }, value: (u, v) => fmtNum(v) });
  });
  const all = pts.flatMap((p) => [p[0], p[1]]);
  const hi = Math.max(1e-9, ...all) * 1.15;
  const width = Math.max(320, Math.min(700, box.clientWidth || 600));
  return new uPlot({
    width, height: 300,
    scales: { x: { time: false, range: () => [0, hi] }, y: { range: () => [0, hi] } },
    axes: [{ label: 'μ*' }, { label: 'σ', size: 60 }],
    series,
  }, data, box);
}

const PALETTE = ['#1f6fb2', '#d2691e', '#2e8b57', '#8b3a9b', '#b22222', '#5f6f00', '#00838f', '#6d4c41'];

/**
 * uPlot data for a metric against one varied parameter: one group per combination of the
 * other varied parameters, each drawn as its mean over replicates with a min-max band.
 */
function sweepPlotData(cases, varied, param, metric) {
  const others = varied.filter((p) => p !== param);
  const groups = new Map();
  const xs = new Set();
  for (const c of cases) {
    const y = c.metrics ? flatNumbers(c.metrics)[metric] : undefined;
    const x = c.params ? c.params[param] : undefined;
    if (typeof y !== 'number' || typeof x !== 'number' || !Number.isFinite(y)) continue;
    const g = others.map((p) => `${p}=${fmtNum(c.params[p])}`).join(', ');
    if (!groups.has(g)) groups.set(g, new Map());
    const byX = groups.get(g);
    if (!byX.has(x)) byX.set(x, []);
    byX.get(x).push(y);
    xs.add(x);
  }
  const xv = [...xs].sort((a, b) => a - b);
  const data = [xv];
  const series = [{ label: param, value: (u, v) => fmtNum(v) }];
  const bands = [];
  [...groups.entries()].slice(0, PALETTE.length).forEach(([g, byX], i) => {
    const color = PALETTE[i];
    const mean = [], min = [], max = [];
    for (const x of xv) {
      const ys = byX.get(x);
      if (!ys) { mean.push(null); min.push(null); max.push(null); continue; }
      mean.push(ys.reduce((a, b) => a + b, 0) / ys.length);
      min.push(Math.min(...ys));
      max.push(Math.max(...ys));
    }
    const base = data.length;
    data.push(max, min, mean);
    const name = g || metric;
    series.push(
      { label: `${name} (max)`, stroke: color, width: 1, dash: [4, 4], alpha: 0.6, points: { show: false }, spanGaps: true, value: (u, v) => fmtNum(v) },
      { label: `${name} (min)`, stroke: color, width: 1, dash: [4, 4], alpha: 0.6, points: { show: false }, spanGaps: true, value: (u, v) => fmtNum(v) },
      { label: `${name} (mean)`, stroke: color, width: 2, points: { show: true, size: 7, fill: color }, spanGaps: true, value: (u, v) => fmtNum(v) });
    bands.push({ series: [base, base + 1], fill: hexAlpha(color, 0.15) });
  });
  return { data, series, bands };
}

function hexAlpha(hex, a) {
  const n = parseInt(hex.slice(1), 16);
  return `rgba(${(n >> 16) & 255},${(n >> 8) & 255},${n & 255},${a})`;
}

// ---------------------------------------------------------------------------------------
// #/cases/ID : one case

function casePage(root, id) {
  document.title = `Case ${id} · mudcrack`;
  const head = h('div');
  const pictures = h('section', { id: 'pictures' });
  const plotSection = h('section', {});
  const cracks = h('section', {});
  const details = h('section', {});
  root.append(h('p', { class: 'crumbs' }, h('a', { href: '#/' }, 'Sweeps'), ' / ', h('span', { id: 'crumb-sweep' }), `case ${id}`),
    head, pictures, plotSection, cracks, details);
  let alive = true;
  let plot = null;
  let shownStatus = null;

  const refresh = async () => {
    let c;
    try {
      c = await api(`/api/cases/${id}`);
    } catch (e) {
      if (alive) setChildren(head, errorBox(e));
      return;
    }
    if (!alive) return;
    setChildren(document.getElementById('crumb-sweep'), h('a', { href: `#/sweeps/${c.sweep_id}` }, `sweep ${c.sweep_id}`), ' / ');
    renderHead(c);
    // The rest changes only with the status.
    if (c.status === shownStatus) return;
    shownStatus = c.status;
    renderDetails(c);
    if (c.status === 'done') {
      renderPictures(c);
      renderSeries(c);
      renderCracks(c);
    } else {
      const note = h('p', { class: 'muted' }, c.status === 'queued' || c.status === 'running'
        ? `The case is ${c.status}: its results come when it is done.`
        : `The case is ${c.status}: it has no results.`);
      setChildren(pictures, h('h2', {}, 'Pictures'), note);
      setChildren(plotSection);
      setChildren(cracks);
    }
  };

  function renderHead(c) {
    const cancellable = c.status === 'queued' || c.status === 'running';
    setChildren(head, 
      h('div', { class: 'title-row' }, h('h1', {}, `Case ${c.id}`),
        h('div', { class: 'actions' }, cancellable ? h('button', {
          class: 'danger', onclick: async (ev) => {
            ev.target.disabled = true;
            try { await api(`/api/cases/${id}/cancel`, { method: 'POST' }); refresh(); } catch (e) { flash(e.message, true); }
          },
        }, 'Cancel case') : null)),
      h('div', { class: 'summary' },
        h('div', {}, statusBadge(c.status), c.status === 'running' ? ` ${Math.round((c.progress || 0) * 100)} %` : ''),
        h('div', {}, h('span', { class: 'muted' }, 'Parameters '), Object.entries(c.params || {}).map(([k, v]) => `${k} = ${fmtNum(v)}`).join(', ') || '–'),
        h('div', {}, h('span', { class: 'muted' }, 'Seed '), c.seed),
        h('div', {}, h('span', { class: 'muted' }, 'Attempts '), `${c.attempts} / ${c.max_attempts}`
          + (c.interruptions ? ` (${c.interruptions} interrupted, not counted)` : '')),
        h('div', {}, h('span', { class: 'muted' }, 'Wall time '), fmtDuration(wallTime(c))),
        c.reused_from ? h('div', {}, h('span', { class: 'muted' }, 'Result reused from '), h('a', { href: `#/cases/${c.reused_from}` }, `case ${c.reused_from}`)) : null),
      c.last_error ? h('div', { class: 'error', id: 'case-error' }, h('strong', {}, c.status === 'failed' ? 'Failed: ' : 'Last error: '), h('pre', {}, c.last_error)) : null);
  }

  /** A definition list of `obj`; with `lines`, each name carries its one-line description. */
  function kvTable(obj, id, lines) {
    return h('dl', { class: 'kv', id }, Object.entries(obj || {}).map(([k, v]) => {
      const what = lines ? lines(k) : '';
      return h('div', {}, h('dt', what ? { title: what } : {}, k, what ? h('span', { class: 'what' }, what) : null),
        h('dd', {}, typeof v === 'object' && v !== null ? JSON.stringify(v) : fmtNum(v, 4)));
    }));
  }

  function renderDetails(c) {
    // The descriptions come once; a page drawn before they arrive is drawn again.
    if (!metricLines.map.size) metricLines.load().then(() => { if (metricLines.map.size && alive) renderDetails(c); });
    setChildren(details,
      h('h2', {}, 'Metrics'), c.metrics ? kvTable(c.metrics, 'case-metrics', (k) => metricLines.of(k)) : h('p', { class: 'muted' }, 'None yet.'),
      h('h2', {}, 'Cost'), c.cost ? kvTable(c.cost, 'case-cost') : h('p', { class: 'muted' }, 'None yet.'),
      h('h2', {}, 'Scene'),
      h('p', { class: 'muted small' }, 'The full scene: reproduce this case alone with ', h('code', {}, 'mudcrack run'), '.'),
      h('details', { open: true }, h('summary', {}, `scene ${c.scene_hash ? c.scene_hash.slice(0, 12) : ''} · engine ${c.engine_version || ''}`),
        h('pre', { class: 'json', id: 'scene-json' }, JSON.stringify(c.scene, null, 2))));
  }

  async function renderPictures(c) {
    setChildren(pictures, h('h2', {}, 'Pictures'), h('p', { class: 'muted' }, 'Loading…'));
    // The water contents of the snapshots: from the case, else from its time series.
    let ws = findArray(c, 'snapshot_w_pct');
    if (!ws) {
      try {
        const snap = await api(`/api/cases/${id}/snapshot`);
        ws = findArray(snap, 'snapshot_w_pct') || findArray(snap, 'available_w_pct') || findArray(snap, 'w_pcts');
      } catch { /* no list there */ }
    }
    ws = (ws || []).filter((w) => typeof w === 'number');
    if (!alive) return;
    const wOrder = [...new Set(ws)].sort((a, b) => b - a); // drying order: wet to dry
    const imgCracks = h('img', { id: 'img-cracks', alt: 'crack pattern' });
    const imgForces = h('img', { id: 'img-forces', alt: 'force chains' });
    const label = h('output', { id: 'w-label' });
    const show = (i) => {
      const w = wOrder.length ? wOrder[i] : null;
      const q = w === null ? '' : `w=${w}&`;
      imgCracks.src = `/api/cases/${id}/image.png?${q}kind=cracks`;
      imgForces.src = `/api/cases/${id}/image.png?${q}kind=forces`;
      label.textContent = w === null ? 'final state' : `w = ${fmtNum(w, 4)} %${i === wOrder.length - 1 ? ' (final)' : ''}`;
    };
    const slider = wOrder.length > 1
      ? h('input', { type: 'range', id: 'w-slider', min: 0, max: wOrder.length - 1, step: 1, value: wOrder.length - 1, oninput: (ev) => show(Number(ev.target.value)) })
      : null;
    setChildren(pictures, h('h2', {}, 'Pictures'),
      h('div', { class: 'slider-row' }, slider ? h('label', { for: 'w-slider' }, 'Snapshot ') : null, slider, label,
        slider ? h('span', { class: 'muted small' }, ` (${wOrder.length} snapshots, wet → dry)`) : null),
      h('div', { class: 'pictures' },
        h('figure', {}, imgCracks, h('figcaption', {}, 'Cracks: broken bonds (micro-cracks) and main cracks')),
        h('figure', {}, imgForces, h('figcaption', {}, 'Force chains: bond and contact forces'))));
    show(Math.max(0, wOrder.length - 1));
  }

  async function renderSeries() {
    setChildren(plotSection, h('h2', {}, 'Time series'), h('p', { class: 'muted' }, 'Loading…'));
    let rows;
    try { rows = await api(`/api/cases/${id}/timeseries`); } catch (e) { setChildren(plotSection, h('h2', {}, 'Time series'), errorBox(e)); return; }
    if (!alive) return;
    rows = Array.isArray(rows) ? rows : (rows.rows || []);
    const cols = rows.length ? Object.keys(rows[0]).filter((k) => k !== 'w_pct' && typeof rows[0][k] === 'number') : [];
    let chosen = cols.includes('bonds_broken') ? ['bonds_broken', ...(cols.includes('base_bonds_broken') ? ['base_bonds_broken'] : [])] : cols.slice(0, 1);
    const box = h('div', { class: 'plot', id: 'series-plot' });
    const pick = h('select', { id: 'series-pick', onchange: (ev) => { chosen = ev.target.value === 'bonds' ? ['bonds_broken', 'base_bonds_broken'].filter((k) => cols.includes(k)) : [ev.target.value]; draw(); } },
      cols.includes('bonds_broken') ? h('option', { value: 'bonds' }, 'bonds broken (all, and soil-base)') : null,
      cols.filter((k) => k !== 'bonds_broken').map((k) => h('option', { value: k }, k)));
    setChildren(plotSection, h('h2', {}, 'Time series'),
      h('div', { class: 'controls' }, h('label', {}, 'Series ', pick), h('span', { class: 'muted small' }, ' against mean water content w (%), drying to the right')),
      box);
    const draw = () => {
      if (plot) { plot.destroy(); plot = null; }
      setChildren(box);
      if (!rows.length) { box.append(h('p', { class: 'muted' }, 'No time series rows.')); return; }
      const sorted = [...rows].sort((a, b) => a.w_pct - b.w_pct);
      const data = [sorted.map((r) => r.w_pct), ...chosen.map((k) => sorted.map((r) => r[k]))];
      plot = new uPlot({
        width: Math.max(320, Math.min(1100, box.clientWidth || 800)), height: 300,
        scales: { x: { time: false, dir: -1 } },
        axes: [{ label: 'w (%)' }, { label: chosen.join(', '), size: 70 }],
        series: [{ label: 'w (%)', value: (u, v) => fmtNum(v, 4) },
          ...chosen.map((k, i) => ({ label: k, stroke: PALETTE[i], width: 2, value: (u, v) => fmtNum(v) }))],
      }, data, box);
    };
    draw();
  }

  async function renderCracks() {
    setChildren(cracks, h('h2', {}, 'Cracks'), h('p', { class: 'muted' }, 'Loading…'));
    let body;
    try { body = await api(`/api/cases/${id}/cracks`); } catch (e) {
      if (alive) setChildren(cracks, h('h2', {}, 'Cracks'), e.status === 404 ? h('p', { class: 'muted', id: 'no-cracks' }, `No crack table: ${e.body.reason || 'not found'}.`) : errorBox(e));
      return;
    }
    if (!alive) return;
    const rows = Array.isArray(body) ? body : (body.cracks || body.rows || []);
    if (!rows.length) { setChildren(cracks, h('h2', {}, 'Cracks'), h('p', { class: 'muted', id: 'no-cracks' }, 'No main cracks.')); return; }
    const keys = Object.keys(rows[0]).filter((k) => typeof rows[0][k] !== 'object' || rows[0][k] === null);
    setChildren(cracks, h('h2', {}, `Cracks (${rows.length})`),
      h('div', { class: 'table-wrap' }, h('table', { class: 'grid', id: 'cracks-table' },
        h('thead', {}, h('tr', {}, keys.map((k) => h('th', { class: 'num' }, k)))),
        h('tbody', {}, rows.map((r) => h('tr', {}, keys.map((k) => h('td', { class: 'num' }, fmtNum(r[k], 4)))))))));
  }

  refresh();
  const unsub = live.subscribe(throttle(refresh, 1000));
  return () => { alive = false; unsub(); if (plot) plot.destroy(); };
}

/** The first array under `key` anywhere in a JSON value. */
function findArray(v, key, depth = 0) {
  if (!v || typeof v !== 'object' || depth > 4) return null;
  if (Array.isArray(v[key])) return v[key];
  for (const x of Object.values(v)) {
    const r = findArray(x, key, depth + 1);
    if (r) return r;
  }
  return null;
}

// ---------------------------------------------------------------------------------------
// #/submit : post a sweep

const EXAMPLE_SWEEP = {
  name: 'basal particle radius',
  base: {
    'sample.length_mm': 8,
    'sample.height_mm': 4,
    'drying.w_final_pct': 22,
  },
  vary: {
    'base.particle_radius_mm': [0.1, 0.3, 0.5],
  },
  mode: 'grid',
  replicates: 1,
};

function submitPage(root) {
  document.title = 'Submit · mudcrack';
  const draft = sessionStorage.getItem('mudcrack.draft');
  const text = h('textarea', { id: 'sweep-json', spellcheck: 'false', rows: 20, oninput: () => { sessionStorage.setItem('mudcrack.draft', text.value); syncGutter(); clearError(); } });
  text.value = draft || JSON.stringify(EXAMPLE_SWEEP, null, 2);
  const gutter = h('div', { class: 'gutter', 'aria-hidden': 'true' });
  const fieldError = h('div', { class: 'field-error', id: 'field-error', role: 'alert', hidden: true });
  const result = h('div', { id: 'submit-result' });
  const submit = h('button', { type: 'submit', id: 'submit-sweep', class: 'primary' }, 'Submit sweep');

  let errLine = -1;
  function syncGutter() {
    const n = text.value.split('\n').length;
    setChildren(gutter, ...Array.from({ length: n }, (_, i) => h('div', { class: i === errLine ? 'err' : '' }, i + 1)));
    gutter.scrollTop = text.scrollTop;
  }
  text.addEventListener('scroll', () => { gutter.scrollTop = text.scrollTop; });
  function clearError() {
    if (errLine === -1 && fieldError.hidden) return;
    errLine = -1;
    fieldError.hidden = true;
    text.classList.remove('invalid');
    syncGutter();
  }

  root.append(
    h('h1', {}, 'Submit a sweep'),
    h('p', { class: 'muted' }, 'A sweep: a ', h('code', {}, 'name'), ', scene overrides in ', h('code', {}, 'base'),
      ' (the dotted names of the scene), what to ', h('code', {}, 'vary'), ' (a list of values, or {from, to, steps}), the ',
      h('code', {}, 'mode'), ' of combining them (grid, zip, or lhs with n), and ', h('code', {}, 'replicates'), ' (seeds per point).'),
    h('form', {
      id: 'submit-form',
      onsubmit: async (ev) => {
        ev.preventDefault();
        clearError();
        setChildren(result);
        submit.disabled = true;
        try {
          const sweep = await api('/api/sweeps', { method: 'POST', body: text.value });
          sessionStorage.removeItem('mudcrack.draft');
          setChildren(result, h('div', { class: 'ok' }, 'Created ', h('a', { href: `#/sweeps/${sweep.id}` }, `sweep ${sweep.id}`), ` with ${sweep.case_count} cases.`));
          setTimeout(() => { if (location.hash === '#/submit') location.hash = `#/sweeps/${sweep.id}`; }, 800);
        } catch (e) {
          showError(e);
        } finally {
          submit.disabled = false;
        }
      },
    },
    h('div', { class: 'editor' }, gutter, text, h('div', { class: 'aside' }, fieldError)),
    h('div', { class: 'actions' }, submit,
      h('button', { type: 'button', onclick: () => { text.value = JSON.stringify(EXAMPLE_SWEEP, null, 2); sessionStorage.removeItem('mudcrack.draft'); clearError(); syncGutter(); } }, 'Reset to the example'))),
    result);
  syncGutter();

  /** Shows {error, field, reason} beside the line of the JSON that holds the field. */
  function showError(e) {
    const b = e instanceof ApiError ? e.body : { error: 'error', field: '', reason: String(e.message || e) };
    const line = lineOfField(text.value, b.field || '');
    errLine = line;
    fieldError.hidden = false;
    fieldError.dataset.field = b.field || '';
    setChildren(fieldError, 
      h('strong', {}, b.error || 'error'), ' ',
      b.field ? h('code', { class: 'field' }, b.field) : null,
      line >= 0 ? h('span', { class: 'muted' }, ` (line ${line + 1})`) : null,
      ': ', b.reason || '');
    text.classList.add('invalid');
    syncGutter();
    // Place the message beside the line it names.
    const lh = parseFloat(getComputedStyle(text).lineHeight) || 18;
    const pad = parseFloat(getComputedStyle(text).paddingTop) || 0;
    fieldError.style.setProperty('--err-top', line >= 0 ? `${pad + line * lh - text.scrollTop}px` : '0px');
    fieldError.classList.toggle('beside', line >= 0);
    if (line >= 0) {
      const lines = text.value.split('\n');
      const start = lines.slice(0, line).reduce((n, l) => n + l.length + 1, 0);
      text.focus();
      text.setSelectionRange(start, start + lines[line].length);
    }
  }
}

/**
 * The line (0-based) of a JSON text where a field the server named is: "vary.base.x[2]" is
 * looked for as the key "base.x" (or "x"), then its parents; -1 when it is nowhere.
 */
function lineOfField(json, field) {
  if (!field) return -1;
  const lines = json.split('\n');
  const path = field.replace(/\[\d+\]/g, '');
  const parts = path.split('.');
  // Longest dotted suffix first: keys are dotted names ("sample.length_mm") inside objects.
  const candidates = [];
  for (let i = 0; i < parts.length; i++) candidates.push(parts.slice(i).join('.'));
  for (let i = parts.length - 1; i > 0; i--) candidates.push(parts.slice(0, i).join('.'));
  for (const key of candidates) {
    const needle = `"${key}"`;
    const idx = lines.findIndex((l) => l.includes(needle + ':') || l.includes(needle + ' :'));
    if (idx >= 0) return idx;
  }
  return -1;
}

// ---------------------------------------------------------------------------------------
// #/calibrations : calibrate the bond laws (laws.tn, laws.ec) to laboratory laws

// The paper's Eqs. 13-14 on a small specimen: a few seconds. Without `base`, the paper's
// 100 x 50 mm specimen (minutes per round).
const EXAMPLE_CALIBRATION = {
  name: 'Eqs. 13-14, small specimen',
  base: { 'tensile.length_mm': 20, 'tensile.width_mm': 10, 'tensile.grip_mm': 2 },
  targets: {
    sigma_t_kpa: { offset: 0, scale: 680.143, rate: 0.124 },
    e_mpa: { offset: 0.736, scale: 229.3, rate: 0.27 },
    w_pct: [16.4, 18.85, 21.3, 23.75, 26.2],
  },
  seeds: [1, 2, 3],
  tolerance: 0.03,
  max_iterations: 8,
};

function calibrationsPage(root) {
  document.title = 'Calibrations · mudcrack';
  const body = h('tbody');
  const status = h('p', { class: 'muted' }, 'Loading…');
  const text = h('textarea', { id: 'calibration-json', spellcheck: 'false', rows: 16 });
  text.value = JSON.stringify(EXAMPLE_CALIBRATION, null, 2);
  const fieldError = h('div', { class: 'field-error', id: 'calibration-error', role: 'alert', hidden: true });
  const submit = h('button', { type: 'submit', id: 'submit-calibration', class: 'primary' }, 'Calibrate');
  root.append(
    h('h1', {}, 'Calibrations'),
    h('p', { class: 'muted' }, 'A calibration finds the bond laws ', h('code', {}, 'laws.tn'), ' and ', h('code', {}, 'laws.ec'),
      ' (Eqs. 15-16) whose direct tensile tests give a soil\'s laboratory strength and modulus (', h('code', {}, 'targets'),
      '; default the paper\'s Eqs. 13-14), on the specimen, packing recipe and seeds of ', h('code', {}, 'base'), ' and ',
      h('code', {}, 'seeds'), '. Give ', h('code', {}, 'targets'), ' as laws (offset + scale exp(-rate w), kPa and MPa) or as ',
      h('code', {}, '{"points": [{"w_pct", "sigma_t_kpa", "e_mpa"}, …]}'), '.'),
    status,
    h('table', { class: 'grid calibrations' },
      h('thead', {}, h('tr', {}, ['#', 'Name', 'Status', 'Rounds', 'Submitted'].map((t) => h('th', { class: ['#', 'Rounds'].includes(t) ? 'num' : '' }, t)))),
      body),
    h('h2', {}, 'New calibration'),
    h('form', {
      id: 'calibration-form',
      onsubmit: async (ev) => {
        ev.preventDefault();
        fieldError.hidden = true;
        submit.disabled = true;
        try {
          const c = await api('/api/calibrations', { method: 'POST', body: text.value });
          location.hash = `#/calibrations/${c.id}`;
        } catch (e) {
          const b = e instanceof ApiError ? e.body : { error: 'error', field: '', reason: String(e.message || e) };
          fieldError.hidden = false;
          fieldError.dataset.field = b.field || '';
          setChildren(fieldError, h('strong', {}, b.error || 'error'), ' ', b.field ? h('code', { class: 'field' }, b.field) : null, ': ', b.reason || '');
        } finally {
          submit.disabled = false;
        }
      },
    }, text, fieldError, h('div', { class: 'actions' }, submit)));

  let alive = true;
  const refresh = async () => {
    try {
      const list = await api('/api/calibrations');
      if (!alive) return;
      status.textContent = list.length ? '' : 'No calibrations yet.';
      setChildren(body, ...list.map((c) => h('tr', { dataset: { calibration: c.id } },
        h('td', { class: 'num' }, c.id),
        h('td', {}, h('a', { href: `#/calibrations/${c.id}` }, c.name)),
        h('td', {}, statusBadge(c.status)),
        h('td', { class: 'num' }, c.rounds),
        h('td', { class: 'small' }, fmtTime(c.created_at)))));
    } catch (e) {
      if (alive) setChildren(status, errorBox(e));
    }
  };
  refresh();
  const timer = setInterval(refresh, 2000);
  return () => { alive = false; clearInterval(timer); };
}

function fmtPct(r) {
  return r === null || r === undefined ? '–' : `${r >= 0 ? '+' : ''}${(100 * r).toFixed(1)} %`;
}

/** mean ± sd, and the misfit (red beyond the calibration's tolerance), at one water content. */
function measuredCell(spread, misfit, digits, tolerance) {
  return h('td', { class: 'num' }, `${fmtNum(spread.mean, digits)} ± ${fmtNum(spread.sd, 2)}`,
    h('span', { class: Math.abs(misfit) <= tolerance ? 'muted small' : 'small bad' }, ` (${fmtPct(misfit)})`));
}

function lawText(law, unit) {
  return `${fmtNum(law.offset, 4)} + ${fmtNum(law.scale, 5)} exp(−${fmtNum(law.rate, 4)} w) ${unit}`;
}

function calibrationPage(root, id) {
  document.title = `Calibration ${id} · mudcrack`;
  const box = h('div', { id: 'calibration' }, h('p', { class: 'muted' }, 'Loading…'));
  root.append(box);
  let alive = true;
  let timer = null;

  const render = (c) => {
    const r = c.result;
    const rows = [];
    if (r) {
      const before = r.iterations[0].points;
      const fit = r.iterations[r.best].points;
      const tol = r.options.tolerance;
      r.check.points.forEach((after, k) => {
        const t = after.target;
        rows.push(h('tr', {},
          h('td', { class: 'num' }, t.w_pct),
          h('td', { class: 'num' }, fmtNum(t.sigma_t_kpa, 4)),
          measuredCell(before[k].sigma_t_kpa, before[k].residual_sigma_t, 4, tol),
          measuredCell(fit[k].sigma_t_kpa, fit[k].residual_sigma_t, 4, tol),
          measuredCell(after.sigma_t_kpa, after.residual_sigma_t, 4, tol),
          h('td', { class: 'num' }, fmtNum(t.e_mpa, 4)),
          measuredCell(before[k].e_mpa, before[k].residual_e, 4, tol),
          measuredCell(fit[k].e_mpa, fit[k].residual_e, 4, tol),
          measuredCell(after.e_mpa, after.residual_e, 4, tol)));
      });
    }
    const useLaws = c.base ? h('button', {
      type: 'button', id: 'use-laws', class: 'primary',
      onclick: () => {
        // The submit form's draft (or its example), with these laws in its `base`.
        let draft;
        try { draft = JSON.parse(sessionStorage.getItem('mudcrack.draft') || 'null'); } catch { draft = null; }
        if (!draft || typeof draft !== 'object' || Array.isArray(draft)) draft = structuredClone(EXAMPLE_SWEEP);
        draft.base = { ...(draft.base || {}), ...c.base };
        sessionStorage.setItem('mudcrack.draft', JSON.stringify(draft, null, 2));
        location.hash = '#/submit';
      },
    }, r && !r.converged ? 'Use this best fit in a sweep' : 'Use these laws in a sweep') : null;
    setChildren(box,
      h('div', { class: 'title-row' }, h('h1', {}, c.name), statusBadge(c.status),
        c.status === 'queued' || c.status === 'running'
          ? h('button', { type: 'button', id: 'cancel-calibration', onclick: async () => {
            try { await api(`/api/calibrations/${id}/cancel`, { method: 'POST' }); refresh(); } catch (e) { flash(e.message, true); }
          } }, 'Cancel') : null),
      h('p', { class: 'muted' }, `Round ${c.rounds} of at most ${c.max_rounds}`,
        r ? `; ${r.tests} tensile tests` : '', c.finished_at && c.started_at ? `, ${fmtDuration(c.finished_at - c.started_at)}` : ''),
      c.status === 'running' ? progressBar(c.rounds / (c.max_rounds + 1), `round ${c.rounds}`) : null,
      c.last_error ? h('div', { class: 'error', id: 'calibration-failure' }, c.last_error) : null,
      r ? [
        h('h2', {}, r.converged ? 'Calibrated laws' : 'Best fit (the targets were not met)'),
        h('ul', { id: 'calibrated-laws' },
          h('li', {}, 'Tn(w) = ', lawText(r.laws.tn, 'N')),
          h('li', {}, 'Ec(w) = ', lawText(r.laws.ec, 'MPa'))),
        r.check.worst_residual > r.options.tolerance
          ? h('p', { class: 'muted small', id: 'check-note' }, `The check misses by up to ${fmtPct(r.check.worst_residual).replace('+', '')}: `,
            'the calibrated laws on the packings the cases deposit, another draw of the packing noise; more seeds average it down.')
          : null,
        h('p', { class: 'muted small' }, 'The laws hold for this calibration\'s packing recipe and specimen (its ', h('code', {}, 'base'), '); the button adds only the laws to the sweep\'s ', h('code', {}, 'base'), '.'),
        h('div', { class: 'actions' }, useLaws),
        h('h2', {}, 'Targets, before and after'),
        h('p', { class: 'muted small' }, 'Mean ± standard deviation over the seeds, and the misfit to the target. Before: the start laws. ',
          'Fit: the calibrated laws on the packings the rounds hold fixed (those the start laws deposit); the tolerance applies here. ',
          'Check: the calibrated laws run as ordinary tensile-test cases, on the packings the cases will deposit; another draw of the packing noise.'),
        h('table', { class: 'grid', id: 'calibration-table' },
          h('thead', {}, h('tr', {}, ['w (%)', 'σt target (kPa)', 'before', 'fit', 'check', 'E target (MPa)', 'before', 'fit', 'check'].map((t) => h('th', { class: 'num' }, t)))),
          h('tbody', {}, rows)),
        c.links.plot ? h('img', { id: 'calibration-plot', class: 'plot', src: c.links.plot, alt: 'Tensile strength and modulus against water content: targets, before and after' }) : null,
        h('h2', {}, 'Laws block'),
        h('pre', { id: 'laws-json' }, JSON.stringify({ laws: r.laws }, null, 2)),
      ] : null,
      h('details', {}, h('summary', {}, 'Spec'), h('pre', {}, JSON.stringify(c.spec, null, 2))));
  };

  const refresh = async () => {
    try {
      const c = await api(`/api/calibrations/${id}`);
      if (!alive) return;
      render(c);
      if (c.status === 'queued' || c.status === 'running') timer = setTimeout(refresh, 1000);
    } catch (e) {
      if (alive) setChildren(box, errorBox(e));
    }
  };
  refresh();
  return () => { alive = false; clearTimeout(timer); };
}

// ---------------------------------------------------------------------------------------
// A transient message at the bottom of the page.

function flash(msg, isError) {
  const el = h('div', { class: `flash${isError ? ' flash-error' : ''}` }, msg);
  document.body.append(el);
  setTimeout(() => el.remove(), 5000);
}

// ---------------------------------------------------------------------------------------
// The header's disk note: shown while the service is low on space (/api/health's `disk`),
// when it claims no case.

const disk = {
  start() {
    this.poll();
    setInterval(() => this.poll(), 10000);
  },

  async poll() {
    const el = document.getElementById('disk');
    let health;
    try { health = await api('/api/health'); } catch { return; /* the live note shows a lost service */ }
    const d = health.disk || {};
    el.hidden = !d.low;
    if (!d.low) return;
    const mib = (b) => (b == null ? '?' : `${fmtNum(b / 2 ** 20, 3)} MiB`);
    el.textContent = `● disk low: ${mib(d.free_bytes)} free`;
    el.title = `the data directory has ${mib(d.free_bytes)} free, below the floor of ${mib(d.min_free_bytes)} `
      + '(serve --min-free-mib), or a write just found it full: no case is claimed until there is room';
  },
};

window.addEventListener('hashchange', route);
live.start();
disk.start();
metricLines.load();
route();
