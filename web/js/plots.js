// Time-series plots on uPlot (canvas): rolling live charts fed from WebSocket frames, and
// review charts over a stored session, zoomable, with the server doing the decimation.

import uPlot from '../vendor/uplot/uPlot.esm.js';

export const COLORS = ['#1f6fd1', '#d1451f', '#1b9e5a', '#8a3fc7', '#c78a00', '#444'];

export const JOINTS = ['hip', 'knee', 'ankle'];
export const CUFFS = ['thigh', 'shank', 'foot'];

const DEG = 180 / Math.PI;

// What each plot shows, per device: [channel, label, scale factor to the unit shown, dashed].
// A BWS unit whose drive runs in speed mode (`drive` 'speed') makes its torque itself: its
// plot shows the set and actual drum speed instead; 'both' (review) shows either that exists.
export function liveLayout(device, torqueJoint = 1, drive = 'torque') {
  if (device === 'bws') {
    const torque = { name: 'Motor torque', title: 'Motor torque and its parts', unit: 'N m', series: [['bws/m_z', 'M_Z', 1], ['bws/m_z_pd', 'PD part', 1, true], ['bws/m_z_comp', 'compensation', 1, true]] };
    const speed = { name: 'Drum speed', title: 'Drum speed: set vs actual', unit: 'rad/s', series: [['bws/phi_d_dot', 'φ′ set', 1, true], ['bws/phi_dot', 'φ′', 1]] };
    return [
      { name: 'Chair position', title: 'Chair position: set vs actual', unit: 'mm', series: [['bws/x_d', 'x set', 1e3, true], ['bws/x', 'x', 1e3]] },
      { name: 'Support force', title: 'Support force', unit: 'N', series: [['bws/support_force', 'support force', 1]] },
      ...(drive === 'speed' ? [speed] : drive === 'both' ? [torque, speed] : [torque]),
      { name: 'Drum angle', title: 'Drum angle: set vs actual', unit: '°', series: [['bws/phi_d', 'φ set', DEG, true], ['bws/phi', 'φ', DEG]] },
      { name: 'Errors', title: 'Errors', unit: 'mm / °', series: [['bws/e_p', 'position error (mm)', 1e3], ['bws/e_a', 'angle error (°)', DEG]] },
    ];
  }
  const j = JOINTS[torqueJoint];
  return [
    {
      name: 'Joint angles', title: 'Joint angles: set (pale) vs actual', unit: '°',
      series: JOINTS.flatMap((name) => [[`limb3/${name}/q_set`, `${name} set`, DEG, true], [`limb3/${name}/q`, name, DEG]]),
      pairs: true,
    },
    { name: 'Tracking error', title: 'Tracking error', unit: '°', series: JOINTS.map((name) => [`limb3/${name}/e`, name, DEG]) },
    { name: 'Interaction force', title: 'Interaction force at the cuffs', unit: 'N', series: JOINTS.map((name, i) => [`limb3/${name}/cuff_force`, CUFFS[i], 1]) },
    {
      name: `${j[0].toUpperCase()}${j.slice(1)} torque`, title: `${j[0].toUpperCase()}${j.slice(1)} torque and its parts`, unit: 'N m',
      series: [[`limb3/${j}/tau`, 'τ total', 1], [`limb3/${j}/tau_position`, 'position (PD) part', 1, true],
        [`limb3/${j}/tau_force`, 'force part', 1, true], [`limb3/${j}/tau_ref`, 'reference τ', 1, true]],
    },
  ];
}

export function channelsOf(layout) {
  return [...new Set(layout.flatMap((p) => p.series.map((s) => s[0])))];
}

function seriesOptions(plot) {
  return plot.series.map(([, label, , dashed], i) => {
    const colour = COLORS[(plot.pairs ? Math.floor(i / 2) : i) % COLORS.length];
    // Hairlines, set-points in a pale tint: in software rendering (no GPU) a dashed or wider
    // 2,000-point line costs the canvas several times a 1 px solid one (measured: 54 against
    // 15 frames/s with four live plots).
    return { label, stroke: dashed ? `${colour}80` : colour, width: 1, spanGaps: true, points: { show: false } };
  });
}

function baseOptions(plot, width, height, extra = {}) {
  return {
    width,
    height,
    title: plot.title,
    legend: { live: false },
    scales: { x: { time: false }, y: { range: safeRange } },
    axes: [
      { label: 's', size: 36, stroke: '#333', grid: { stroke: '#e6e6e6' } },
      { label: plot.unit, size: 56, stroke: '#333', grid: { stroke: '#e6e6e6' } },
    ],
    series: [{ label: 't (s)' }, ...seriesOptions(plot)],
    ...extra,
  };
}

// uPlot's own range for finite data; a fixed one when a plot has no number yet (all gaps),
// where its tick search would otherwise never end.
function safeRange(u, min, max) {
  if (!Number.isFinite(min) || !Number.isFinite(max)) return [0, 1];
  return uPlot.rangeNum(min, max, 0.1, true);
}

// Missing values are gaps (null) for uPlot, never NaN.
const gap = (v) => (Number.isFinite(v) ? v : null);

function widthOf(el) {
  return Math.max(280, Math.floor(el.getBoundingClientRect().width || 600));
}

// A fixed-capacity ring per series: a live plot keeps the last `windowS` seconds.
export class RollingChart {
  constructor(container, plot, { windowS = 10, pointsPerS = 480, height = 190 } = {}) {
    this.plot = plot;
    this.capacity = Math.ceil(windowS * pointsPerS);
    this.windowS = windowS;
    this.t = new Float64Array(this.capacity);
    this.values = plot.series.map(() => new Float64Array(this.capacity));
    this.length = 0;
    this.head = 0;
    this.dirty = false;
    this.updates = 0;
    const el = document.createElement('div');
    el.className = 'chart';
    container.append(el);
    this.el = el;
    this.chart = new uPlot(baseOptions(plot, widthOf(container), height), [[], ...plot.series.map(() => [])], el);
  }

  push(t, row) {
    const i = this.head;
    this.t[i] = t;
    for (let s = 0; s < row.length; s++) this.values[s][i] = row[s];
    this.head = (i + 1) % this.capacity;
    this.length = Math.min(this.length + 1, this.capacity);
    this.dirty = true;
  }

  // A frame from `/api/ws`: every tick, or min and max per bucket when decimated.
  pushFrame(frame) {
    const index = this.plot.series.map(([name, , scale]) => [name, scale]);
    if (frame.series) {
      for (let k = 0; k < frame.t_s.length; k++) {
        this.push(frame.t_s[k], index.map(([name, scale]) => (frame.series[name]?.[k] ?? NaN) * scale));
      }
    } else if (frame.min) {
      const half = frame.t_s.length > 1 ? (frame.t_s[1] - frame.t_s[0]) / 2 : 0.0005;
      for (let k = 0; k < frame.t_s.length; k++) {
        this.push(frame.t_s[k], index.map(([name, scale]) => (frame.min[name]?.[k] ?? NaN) * scale));
        this.push(frame.t_s[k] + half, index.map(([name, scale]) => (frame.max[name]?.[k] ?? NaN) * scale));
      }
    }
  }

  draw() {
    if (!this.dirty) return;
    this.dirty = false;
    const n = this.length;
    const start = (this.head - n + this.capacity) % this.capacity;
    const take = (ring) => {
      const out = new Array(n);
      for (let k = 0; k < n; k++) out[k] = gap(ring[(start + k) % this.capacity]);
      return out;
    };
    const t = take(this.t);
    const latest = t[n - 1] ?? 0;
    this.chart.setData([t, ...this.values.map(take)], false);
    this.chart.setScale('x', { min: latest - this.windowS, max: latest });
    this.updates++;
  }

  // The newest value of each series, for tests and the readouts.
  latest() {
    if (!this.length) return null;
    const i = (this.head - 1 + this.capacity) % this.capacity;
    return this.values.map((v) => v[i]);
  }

  resize(width) {
    this.chart.setSize({ width, height: this.chart.height });
  }

  destroy() {
    this.chart.destroy();
    this.el.remove();
  }
}

// Interleaves a decimated window's minima and maxima so the line passes through every peak.
export function windowToColumns(window, plot) {
  const byName = new Map(window.series.map((s) => [s.name, s]));
  if (!window.decimated) {
    return [window.t_s, ...plot.series.map(([name, , scale]) => {
      const values = byName.get(name)?.values;
      return window.t_s.map((_, k) => gap((values?.[k] ?? NaN) * scale));
    })];
  }
  const t = [];
  const cols = plot.series.map(() => []);
  const n = window.t_s.length;
  for (let k = 0; k < n; k++) {
    const next = k + 1 < n ? window.t_s[k + 1] : window.t_s[k] + (window.t_s[k] - (window.t_s[k - 1] ?? window.t_s[k]));
    t.push(window.t_s[k], (window.t_s[k] + next) / 2);
    plot.series.forEach(([name, , scale], s) => {
      const series = byName.get(name);
      cols[s].push(gap((series?.min?.[k] ?? NaN) * scale), gap((series?.max?.[k] ?? NaN) * scale));
    });
  }
  return [t, ...cols];
}

// A chart over stored data. Dragging across it zooms: `onZoom(from, to)` fetches that span
// again at full resolution (the server decimates to the pixels).
export function staticChart(container, plot, data, { height = 240, onZoom } = {}) {
  const el = document.createElement('div');
  el.className = 'chart';
  container.append(el);
  const options = baseOptions(plot, widthOf(container), height, {
    // Hovering a stored plot reads its values off the legend.
    legend: { live: true },
    cursor: { drag: { x: true, y: false, setScale: false } },
    hooks: {
      setSelect: [(u) => {
        if (u.select.width < 4 || !onZoom) return;
        const from = u.posToVal(u.select.left, 'x');
        const to = u.posToVal(u.select.left + u.select.width, 'x');
        u.setSelect({ left: 0, width: 0, top: 0, height: 0 }, false);
        onZoom(from, to);
      }],
    },
  });
  const chart = new uPlot(options, data, el);
  return {
    chart,
    el,
    setData(columns) {
      chart.setData(columns);
    },
    destroy() {
      chart.destroy();
      el.remove();
    },
  };
}

// Two sessions on one time axis (each from its own start): uPlot.join aligns their samples.
export function joinColumns(a, b) {
  return uPlot.join([a, b]);
}

// A trend over sessions: x is the session's start (a date axis).
export function trendChart(container, title, unit, labels, columns) {
  const el = document.createElement('div');
  el.className = 'chart';
  container.append(el);
  const chart = new uPlot({
    width: widthOf(container),
    height: 240,
    title,
    // A minute either side at least: one session (or a day's few) would otherwise spread
    // over years.
    scales: { x: { time: true, range: (u, min, max) => { const pad = Math.max(60, (max - min) * 0.05); return [min - pad, max + pad]; } } },
    axes: [{ stroke: '#333', grid: { stroke: '#e6e6e6' } }, { label: unit, size: 60, stroke: '#333', grid: { stroke: '#e6e6e6' } }],
    series: [{ label: 'session' }, ...labels.map((label, i) => ({ label, stroke: COLORS[i % COLORS.length], width: 2, spanGaps: true, points: { show: true, size: 8, fill: COLORS[i % COLORS.length] } }))],
  }, columns, el);
  return chart;
}
