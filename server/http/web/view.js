// A Canvas 2D top view of the ground plane in metres: +x right, +y up. Owns
// the world <-> screen transform (wheel zoom around the cursor, drag pan,
// fit), and draws the grid, the scale bar, trajectories and positions.
const NICE = [1, 2, 5];

// The 1-2-5 step nearest above `raw`.
function niceStep(raw) {
  const p = Math.pow(10, Math.floor(Math.log10(raw)));
  for (const n of NICE) if (n * p >= raw) return n * p;
  return 10 * p;
}

// Okabe & Ito's colour-blind-safe qualitative colours (black replaced by a
// light grey, for the dark background).
const PALETTE = ['#e69f00', '#56b4e9', '#009e73', '#f0e442', '#0072b2', '#d55e00', '#cc79a7',
                 '#d9d9d9'];

// A track's colour: consecutive track ids of a stream get different
// colours (a stream's ids start at a colour of its own); the same id always
// gets the same one.
export function colorOf(key) {
  const s = String(key);
  const colon = s.lastIndexOf(':');
  const track = Number(s.slice(colon + 1));
  let h = 0;
  for (const c of colon >= 0 && Number.isInteger(track) ? s.slice(0, colon) : s) {
    h = (h * 31 + c.charCodeAt(0)) >>> 0;
  }
  const index = colon >= 0 && Number.isInteger(track) ? h + track : h;
  return PALETTE[index % PALETTE.length];
}

export class View {
  constructor(canvas, onChange) {
    this.canvas = canvas;
    this.ctx = canvas.getContext('2d');
    this.scale = 40;           // pixels per metre
    this.cx = 0; this.cy = 0;  // world point at the canvas centre
    this.onChange = onChange;
    this.cursor = null;        // world position under the mouse
    this.resize();
    new ResizeObserver(() => { this.resize(); onChange(); }).observe(canvas);
    canvas.addEventListener('wheel', (e) => this.wheel(e), { passive: false });
    canvas.addEventListener('pointerdown', (e) => this.down(e));
    canvas.addEventListener('pointermove', (e) => this.move(e));
    canvas.addEventListener('pointerup', (e) => this.up(e));
    canvas.addEventListener('pointerleave', () => { this.cursor = null; onChange(); });
  }

  resize() {
    const dpr = window.devicePixelRatio || 1;
    const r = this.canvas.getBoundingClientRect();
    this.w = Math.max(1, r.width); this.h = Math.max(1, r.height);
    this.canvas.width = Math.round(this.w * dpr);
    this.canvas.height = Math.round(this.h * dpr);
    this.ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  }

  toScreen(x, y) { return [this.w / 2 + (x - this.cx) * this.scale, this.h / 2 - (y - this.cy) * this.scale]; }
  toWorld(sx, sy) { return [this.cx + (sx - this.w / 2) / this.scale, this.cy - (sy - this.h / 2) / this.scale]; }

  // Shows [xmin, ymin, xmax, ymax] with a margin.
  fit(b) {
    if (!b || !isFinite(b[0])) return;
    const w = Math.max(b[2] - b[0], 1), h = Math.max(b[3] - b[1], 1);
    this.scale = Math.min(this.w / w, this.h / h) * 0.9;
    this.cx = (b[0] + b[2]) / 2; this.cy = (b[1] + b[3]) / 2;
    this.onChange();
  }

  wheel(e) {
    e.preventDefault();
    const [wx, wy] = this.toWorld(e.offsetX, e.offsetY);
    const f = Math.exp(-e.deltaY * 0.0015);
    this.scale = Math.min(5000, Math.max(0.05, this.scale * f));
    // Keep the world point under the cursor where it was.
    const [nx, ny] = this.toWorld(e.offsetX, e.offsetY);
    this.cx += wx - nx; this.cy += wy - ny;
    this.onChange();
  }

  down(e) {
    this.drag = { x: e.offsetX, y: e.offsetY, cx: this.cx, cy: this.cy, moved: false };
    this.canvas.setPointerCapture(e.pointerId);
  }
  move(e) {
    this.cursor = this.toWorld(e.offsetX, e.offsetY);
    this.mouse = [e.offsetX, e.offsetY];
    if (this.drag) {
      const dx = e.offsetX - this.drag.x, dy = e.offsetY - this.drag.y;
      if (Math.abs(dx) + Math.abs(dy) > 3) this.drag.moved = true;
      if (this.drag.moved) {
        this.canvas.classList.add('dragging');
        this.cx = this.drag.cx - dx / this.scale;
        this.cy = this.drag.cy + dy / this.scale;
      }
    }
    this.onChange();
  }
  up(e) {
    const clicked = this.drag && !this.drag.moved;
    this.drag = null;
    this.canvas.classList.remove('dragging');
    if (clicked && this.onClick) this.onClick(e.offsetX, e.offsetY);
  }

  clear() {
    const c = this.ctx;
    c.fillStyle = '#0c1014';
    c.fillRect(0, 0, this.w, this.h);
  }

  grid(unit) {
    const c = this.ctx;
    const step = niceStep(80 / this.scale);
    const [x0, y1] = this.toWorld(0, 0), [x1, y0] = this.toWorld(this.w, this.h);
    c.lineWidth = 1;
    c.font = '11px ui-monospace, monospace';
    c.fillStyle = '#5d6b78';
    for (let x = Math.ceil(x0 / step) * step; x <= x1; x += step) {
      const [sx] = this.toScreen(x, 0);
      c.strokeStyle = Math.abs(x) < step / 2 ? '#3b4a58' : '#1c242c';
      c.beginPath(); c.moveTo(Math.round(sx) + .5, 0); c.lineTo(Math.round(sx) + .5, this.h); c.stroke();
      if (sx > 28) c.fillText(+x.toFixed(6) + '', sx + 3, 12);  // clear of the y labels
    }
    for (let y = Math.ceil(y0 / step) * step; y <= y1; y += step) {
      const [, sy] = this.toScreen(0, y);
      c.strokeStyle = Math.abs(y) < step / 2 ? '#3b4a58' : '#1c242c';
      c.beginPath(); c.moveTo(0, Math.round(sy) + .5); c.lineTo(this.w, Math.round(sy) + .5); c.stroke();
      if (sy > 24) c.fillText(+y.toFixed(6) + '', 3, sy - 3);
    }
    // Scale bar, bottom left: a nice length near 120 px.
    const len = niceStep(120 / this.scale), px = len * this.scale;
    const bx = 16, by = this.h - 18;
    c.strokeStyle = '#d8dee4'; c.lineWidth = 2;
    c.beginPath(); c.moveTo(bx, by - 5); c.lineTo(bx, by); c.lineTo(bx + px, by); c.lineTo(bx + px, by - 5); c.stroke();
    c.fillStyle = '#d8dee4';
    c.fillText(`${+len.toFixed(6)} ${unit}`, bx + px / 2 - 12, by - 8);
  }

  // A polyline of world points; `emph` draws it wide, `dim` faint (behind
  // a selection).
  path(xs, ys, color, emph, dim) {
    if (xs.length === 0) return;
    const c = this.ctx;
    c.strokeStyle = color;
    c.globalAlpha = emph ? 1 : dim ? 0.25 : 0.75;
    c.lineWidth = emph ? 3.5 : 1.6;
    c.lineJoin = 'round';
    c.beginPath();
    for (let i = 0; i < xs.length; ++i) {
      const [sx, sy] = this.toScreen(xs[i], ys[i]);
      if (i === 0) c.moveTo(sx, sy); else c.lineTo(sx, sy);
    }
    c.stroke();
    c.globalAlpha = 1;
  }

  dot(x, y, color, label, emph) {
    const c = this.ctx;
    const [sx, sy] = this.toScreen(x, y);
    c.fillStyle = color;
    c.strokeStyle = '#0c1014';
    c.lineWidth = 2;
    c.beginPath(); c.arc(sx, sy, emph ? 7 : 5, 0, 2 * Math.PI); c.fill(); c.stroke();
    if (label) {
      c.font = '11px ui-monospace, monospace';
      c.fillStyle = '#d8dee4';
      c.fillText(label, sx + 8, sy - 6);
    }
  }
}
