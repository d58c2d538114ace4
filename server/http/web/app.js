// The MOANA trajectory viewer: loads the site's trajectories, draws them on
// a top view of the ground plane, scrubs time through /snapshot, charts
// occupancy, and follows the live tracker through /events.
import { get, getAll, follow } from './api.js';
import { View, colorOf } from './view.js';

const $ = (id) => document.getElementById(id);
const state = {
  tracks: new Map(),      // "stream:track" -> {id, stream, track_id, t, x, y, speed, color}
  bounds: null,           // [xmin, ymin, xmax, ymax]
  tmin: 0, tmax: 0,       // unix ms
  t: 0,                   // the scrubber's time (unix ms)
  positions: [],          // [{id, track_id, x, y, speed_mps}] at state.t
  occupancy: null,        // {t_ms: [], tracks: []}
  selected: null, hover: null,
  unit: 'm',
  streams: new Map(),     // id -> the stream's JSON (/api/v1/streams)
  space: undefined,       // ?space= while a self-calibrated stream is shown
  live: null,             // stop function while following
  livePos: new Map(),     // id -> {x, y, t}
  playing: false,
};

const view = new View($('view'), () => schedule());
window.__moanaView = view;  // for tests/web/viewer_drive.mjs
window.__moanaState = state;
view.onClick = (sx, sy) => select(nearest(sx, sy));

let frameRequested = false;
function schedule() {
  if (frameRequested) return;
  frameRequested = true;
  requestAnimationFrame(() => { frameRequested = false; draw(); });
}

function status(text) { $('status').textContent = text; }
// Wall-clock times as UTC; times before 2000 are a sequence's own clock (a
// synthetic or replayed sequence that starts at 0), shown as seconds.
const kYear2000Ms = 946684800000;
const fmtTime = (ms) => Math.abs(ms) < kYear2000Ms
  ? `t = ${(ms / 1000).toFixed(3)} s`
  : new Date(ms).toISOString().replace('T', ' ').replace('Z', ' UTC');
const fmt = (v, d = 2) => (v === undefined || v === null) ? '–' : Number(v).toFixed(d);

// ---------------------------------------------------------------- loading

async function load() {
  status('loading…');
  try {
    const site = await get('/api/v1/site');
    $('site').textContent = `site ${site.site}`;
    const streams = await getAll('/api/v1/streams');
    const sel = $('stream');
    const chosen = sel.value;
    sel.length = 1;
    state.streams = new Map(streams.map((s) => [s.id, s]));
    for (const s of streams) sel.add(new Option(`${s.id} (${streamUnitLabel(s)})`, s.id));
    sel.value = chosen;
    await loadTrajectories();
  } catch (e) {
    status(`error: ${e.message}`);
  }
}

// A stream opened without a camera that calibrates itself has "mixed"
// points: image pixels until its camera is adopted (ground_from_frame),
// ground metres after. Once it has a camera the view shows its ground part
// in metres; before, its image part in pixels, as a 2D stream.
const calibrated = (s) => s.space === 'mixed' && s.ground_from_frame !== null && s.ground_from_frame !== undefined;
const viewSpaceOf = (s) => (s.space === 'ground_m' || calibrated(s) ? 'ground_m' : 'image_px');
function streamUnitLabel(s) {
  if (s.space !== 'mixed') return s.space === 'ground_m' ? 'm' : 'px';
  return calibrated(s) ? `m from frame ${s.ground_from_frame}` : 'px, self-calibrating';
}

// The unit and the ?space= of the streams in view, and the calibration note.
function chooseSpace() {
  const id = $('stream').value;
  const shown = id ? [state.streams.get(id)].filter(Boolean) : [...state.streams.values()];
  state.unit = shown.length && shown.every((s) => viewSpaceOf(s) === 'image_px') ? 'px' : 'm';
  state.space = shown.some((s) => s.space === 'mixed') ? (state.unit === 'm' ? 'ground_m' : 'image_px') : undefined;
  const notes = shown.filter((s) => s.space === 'mixed').map(calibrationNote);
  const el = $('calibration');
  el.replaceChildren(...notes.map((n) => Object.assign(document.createElement('div'), { textContent: n })));
  el.hidden = notes.length === 0;
}

const pm = (v, sd, d, unit) => `${fmt(v, d)}${Number.isFinite(sd) ? ` ± ${fmt(sd, d)}` : ''} ${unit}`;
function calibrationNote(s) {
  const c = s.self_calibration || {};
  const who = state.streams.size > 1 ? `${s.id}: ` : '';
  if (calibrated(s)) {
    return `${who}self-calibrated at frame ${s.ground_from_frame} (focal ${pm(c.focal_px, c.focal_sd_px, 0, 'px')}` +
      `${c.focal_from_prior ? ' from the prior' : ''}, tilt ${pm(c.tilt_deg, c.tilt_sd_deg, 1, '°')}, ` +
      `height ${pm(c.camera_height_m, c.camera_height_sd_m, 2, 'm')}) · ground metres from frame ` +
      `${s.ground_from_frame} on; the image-space points before it are not drawn`;
  }
  if (c.state === 'refused') return `${who}self-calibration refused: ${c.reason} · image space (px)`;
  return `${who}self-calibrating: tracked in 2D, drawn in image space (px) until its camera is calibrated`;
}

async function loadTrajectories() {
  const stream = $('stream').value;
  const started = performance.now();
  chooseSpace();
  const rows = await getAll('/api/v1/trajectories', { stream, space: state.space, max_points: 400, _size: 1000 }, 20);
  state.tracks.clear();
  let b = [Infinity, Infinity, -Infinity, -Infinity], tmin = Infinity, tmax = -Infinity;
  for (const r of rows) {
    state.tracks.set(r.id, { ...r, speed: r.mean_speed_mps, color: colorOf(r.id) });
    for (let i = 0; i < r.x.length; ++i) {
      b = [Math.min(b[0], r.x[i]), Math.min(b[1], r.y[i]), Math.max(b[2], r.x[i]), Math.max(b[3], r.y[i])];
    }
    if (r.t.length) { tmin = Math.min(tmin, r.t[0]); tmax = Math.max(tmax, r.t[r.t.length - 1]); }
  }
  state.bounds = isFinite(b[0]) ? b : null;
  state.tmin = isFinite(tmin) ? tmin : 0;
  state.tmax = isFinite(tmax) ? tmax : 0;
  view.fit(state.bounds);
  listTracks();
  const ms = Math.round(performance.now() - started);
  status(`${rows.length} tracks · ${ms} ms`);
  setTime(state.tmin + (state.tmax - state.tmin) / 2);
  loadOccupancy();
}

async function loadOccupancy() {
  const span = Math.max(1, state.tmax - state.tmin);
  const bin_s = Math.max(0.01, span / 1000 / 300);
  try {
    const o = await get('/api/v1/stats/occupancy', {
      stream: $('stream').value, bin_s, _shape: 'columns',
      start: state.tmin / 1000, end: (state.tmax + 1) / 1000,
    });
    state.occupancy = o.count ? o.columns : null;
  } catch (e) { state.occupancy = null; }
  drawOccupancy();
}

function listTracks() {
  const ol = $('tracks');
  ol.replaceChildren();
  const tracks = [...state.tracks.values()].sort((a, b) => a.stream.localeCompare(b.stream) || a.track_id - b.track_id);
  $('track-count').textContent = `(${tracks.length})`;
  for (const t of tracks.slice(0, 500)) {
    const li = document.createElement('li');
    li.dataset.id = t.id;
    li.innerHTML = `<span class="swatch" style="background:${t.color}"></span><span></span><span class="speed"></span>`;
    li.children[1].textContent = `#${t.track_id}` + ($('stream').value ? '' : ` ${t.stream}`);
    li.children[2].textContent = `${fmt(t.speed)} ${state.unit}/s`;
    li.onclick = () => select(t.id);
    ol.append(li);
  }
}

// ------------------------------------------------------------------ time

let snapshotInFlight = false, snapshotWanted = false;
async function fetchSnapshot() {
  if (state.live) return;
  if (snapshotInFlight) { snapshotWanted = true; return; }
  snapshotInFlight = true;
  try {
    const s = await get('/api/v1/snapshot', { t: state.t / 1000, stream: $('stream').value, space: state.space });
    state.positions = s.rows;
  } catch (e) { status(`snapshot: ${e.message}`); }
  snapshotInFlight = false;
  draw();  // now, not at the next animation frame: headless screenshots may never see one
  if (snapshotWanted) { snapshotWanted = false; fetchSnapshot(); }
}

function setTime(ms) {
  state.t = Math.min(Math.max(ms, state.tmin), state.tmax);
  const span = state.tmax - state.tmin;
  $('time').value = span > 0 ? Math.round(((state.t - state.tmin) / span) * 1000) : 0;
  $('time-label').textContent = `${fmtTime(state.t)} · +${fmt((state.t - state.tmin) / 1000, 1)} s`;
  drawOccupancy();
  fetchSnapshot();
}

$('time').addEventListener('input', (e) => {
  setTime(state.tmin + (e.target.value / 1000) * (state.tmax - state.tmin));
});

let lastTick = 0;
function play(now) {
  if (!state.playing) return;
  if (lastTick) setTime(state.t + (now - lastTick));
  lastTick = now;
  if (state.t >= state.tmax) togglePlay();
  else requestAnimationFrame(play);
}
function togglePlay() {
  state.playing = !state.playing;
  $('play').innerHTML = state.playing ? '&#10074;&#10074;' : '&#9654;';
  lastTick = 0;
  if (state.playing) {
    if (state.t >= state.tmax) setTime(state.tmin);
    requestAnimationFrame(play);
  }
}
$('play').onclick = togglePlay;

// ------------------------------------------------------------- selection

// The track whose drawn path passes nearest (within 8 px) to a screen point.
function nearest(sx, sy) {
  let best = null, bestD = 8 * 8;
  for (const t of state.tracks.values()) {
    let [px, py] = view.toScreen(t.x[0], t.y[0]);
    for (let i = 0; i < t.x.length; ++i) {
      const [qx, qy] = view.toScreen(t.x[i], t.y[i]);
      const dx = qx - px, dy = qy - py, len = dx * dx + dy * dy;
      const f = len > 0 ? Math.max(0, Math.min(1, ((sx - px) * dx + (sy - py) * dy) / len)) : 0;
      const ex = px + f * dx - sx, ey = py + f * dy - sy, d = ex * ex + ey * ey;
      if (d < bestD) { bestD = d; best = t.id; }
      px = qx; py = qy;
    }
  }
  return best;
}

async function select(id) {
  state.selected = id;
  for (const li of $('tracks').children) li.classList.toggle('selected', li.dataset.id === id);
  schedule();
  const panel = $('selection');
  if (!id) { panel.innerHTML = '<h2>Track</h2><p class="muted">Click a trajectory to select it.</p>'; return; }
  try {
    const t = await get(`/api/v1/tracks/${encodeURIComponent(id)}`);
    const csv = `/api/v1/export/tracks.csv?stream=${encodeURIComponent(t.stream)}&track=${t.track_id}`;
    panel.innerHTML = `<h2>Track <span style="color:${colorOf(id)}">#${t.track_id}</span></h2><dl></dl>
      <p><a href="${csv}" style="color:var(--accent)">points as CSV</a></p>`;
    const rows = [['stream', t.stream], ['state', t.state], ['start', fmtTime(t.start_ms)],
      ['duration', `${fmt(t.duration_s, 1)} s`], ['points', t.point_count],
      ['path', `${fmt(t.path_length_m)} ${state.unit}`], ['mean speed', `${fmt(t.mean_speed_mps)} ${state.unit}/s`],
      ['first', `${fmt(t.first?.[0])}, ${fmt(t.first?.[1])}`], ['last', `${fmt(t.last?.[0])}, ${fmt(t.last?.[1])}`]];
    const dl = panel.querySelector('dl');
    for (const [k, v] of rows) {
      const dt = document.createElement('dt'); dt.textContent = k;
      const dd = document.createElement('dd'); dd.textContent = v;
      dl.append(dt, dd);
    }
  } catch (e) { panel.innerHTML = `<h2>Track</h2><p>${e.message}</p>`; }
}

// ------------------------------------------------------------------ live

function toggleLive(on) {
  if (state.live) { state.live(); state.live = null; }
  if (!on) { status('stopped following'); state.livePos.clear(); fetchSnapshot(); return; }
  state.live = follow({ stream: $('stream').value }, onUpdate, (s) => status(s));
}
$('live').onchange = (e) => toggleLive(e.target.checked);

function onUpdate(u) {
  // A self-calibrated stream's update in the other space than the view's.
  const points = u.space && state.space && u.space !== state.space ? [] : u.points;
  for (const p of points) {
    const id = `${u.stream}:${p.track_id}`;
    let t = state.tracks.get(id);
    if (!t) {
      t = { id, stream: u.stream, track_id: p.track_id, t: [], x: [], y: [], speed: 0, color: colorOf(id) };
      state.tracks.set(id, t);
      listSoon();
    }
    t.t.push(p.t_ms); t.x.push(p.x); t.y.push(p.y);
    if (t.x.length > 2000) { t.t.shift(); t.x.shift(); t.y.shift(); }
    state.livePos.set(id, { x: p.x, y: p.y, t: p.t_ms });
    state.tmax = Math.max(state.tmax, p.t_ms);
    if (!state.tmin) state.tmin = p.t_ms;
  }
  for (const e of u.events) if (e.type === 'deleted') state.livePos.delete(`${u.stream}:${e.track_id}`);
  if (u.kind === 'frame') {
    state.t = u.t_ms;
    const span = state.tmax - state.tmin;
    $('time').value = span > 0 ? Math.round(((state.t - state.tmin) / span) * 1000) : 1000;
    $('time-label').textContent = `${fmtTime(u.t_ms)} · live #${u.seq}`;
    state.positions = [...state.livePos.entries()]
      .filter(([, p]) => u.t_ms - p.t < 2000)
      .map(([id, p]) => ({ id, track_id: Number(id.slice(id.lastIndexOf(':') + 1)), x: p.x, y: p.y }));
  }
  schedule();
}

// The track list at most once a second while live tracks keep appearing.
let listTimer = null;
function listSoon() {
  if (listTimer) return;
  listTimer = setTimeout(() => { listTimer = null; listTracks(); drawOccupancy(); }, 1000);
}

// ------------------------------------------------------------------ draw

function draw() {
  view.clear();
  view.grid(state.unit);
  const sel = state.selected;
  const hover = view.mouse && !view.drag ? nearest(...view.mouse) : null;
  for (const t of state.tracks.values()) {
    if (t.id !== sel && t.id !== hover) view.path(t.x, t.y, t.color, false, !!sel);
  }
  for (const id of [hover, sel]) {
    const t = id && state.tracks.get(id);
    if (t) view.path(t.x, t.y, t.color, true);
  }
  for (const p of state.positions) view.dot(p.x, p.y, colorOf(p.id), `${p.track_id}`, p.id === sel);
  const tip = $('tooltip');
  if (hover && view.mouse) {
    const t = state.tracks.get(hover);
    tip.textContent = `${t.id} · ${fmt(t.speed)} ${state.unit}/s`;
    tip.style.left = `${view.mouse[0] + 14}px`;
    tip.style.top = `${view.mouse[1] + 14}px`;
    tip.hidden = false;
  } else {
    tip.hidden = true;
  }
  $('cursor').textContent = view.cursor
    ? `x ${fmt(view.cursor[0])} ${state.unit}  y ${fmt(view.cursor[1])} ${state.unit}  ·  ${fmt(view.scale, 1)} px/${state.unit}`
    : `${fmt(view.scale, 1)} px/${state.unit}`;
}

function drawOccupancy() {
  const canvas = $('occupancy'), range = $('time');
  const dpr = window.devicePixelRatio || 1;
  const w = canvas.clientWidth, h = canvas.clientHeight;
  canvas.width = w * dpr; canvas.height = h * dpr;
  const c = canvas.getContext('2d');
  c.setTransform(dpr, 0, 0, dpr, 0, 0);
  c.clearRect(0, 0, w, h);
  // Aligned with the scrubber's track, so that a bar sits over its time.
  const x0 = range.offsetLeft - canvas.offsetLeft + 8, x1 = x0 + range.offsetWidth - 16;
  const o = state.occupancy;
  const span = Math.max(1, state.tmax - state.tmin);
  const xOf = (ms) => x0 + ((ms - state.tmin) / span) * (x1 - x0);
  if (o) {
    const max = Math.max(1, ...o.tracks);
    const bw = Math.max(1, (x1 - x0) / o.tracks.length);
    c.fillStyle = '#2f5f8f';
    for (let i = 0; i < o.tracks.length; ++i) {
      const bh = (o.tracks[i] / max) * (h - 12);
      c.fillRect(xOf(o.t_ms[i]), h - bh, bw, bh);
    }
    c.fillStyle = '#8593a0';
    c.font = '10px ui-monospace, monospace';
    c.fillText(`${max} people`, x0, 10);
  }
  c.strokeStyle = '#4fa3ff';
  c.lineWidth = 1.5;
  c.beginPath(); c.moveTo(xOf(state.t), 0); c.lineTo(xOf(state.t), h); c.stroke();
}

$('fit').onclick = () => view.fit(state.bounds);
$('stream').onchange = () => { select(null); loadTrajectories(); if (state.live) toggleLive(true); };
window.addEventListener('keydown', (e) => {
  if (e.target.tagName === 'INPUT' && e.target.type !== 'range') return;
  if (e.key === 'f' || e.key === 'F') view.fit(state.bounds);
  if (e.key === ' ') { e.preventDefault(); togglePlay(); }
  if (e.key === 'Escape') select(null);
});
window.addEventListener('resize', drawOccupancy);

load();
