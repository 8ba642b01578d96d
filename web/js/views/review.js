// A stored session: its plots over the whole length (drag to zoom; the server decimates to
// the pixels), metrics with units, notes, and the exports.

import { get, put, query } from '../api.js';
import { h, clear, number, when, field, showError, clearErrors, notify } from '../dom.js';
import { liveLayout, channelsOf, staticChart, windowToColumns, JOINTS } from '../plots.js';
import { OUTCOMES } from './sessions.js';

const DEG = 180 / Math.PI;
export const POINTS = 1500;

export async function fetchWindow(sessionId, layout, from, to) {
  return get(`/api/sessions/${sessionId}/samples${query({
    channels: channelsOf(layout).join(','), max_points: POINTS, from_s: from, to_s: to,
  })}`);
}

// The layout of a stored session's plots: the live one, restricted to the channels it has.
export function reviewLayout(session, torqueJoint) {
  const have = new Set(session.channels);
  return liveLayout(session.device, torqueJoint, 'both')
    .map((plot) => ({ ...plot, series: plot.series.filter(([name]) => have.has(name)) }))
    .filter((plot) => plot.series.length);
}

export async function render(main, params, app) {
  const s = await get(`/api/sessions/${params.id}`);
  const patient = s.patient_id ? await get(`/api/patients/${s.patient_id}`).catch(() => null) : null;
  const plots = h('div', { class: 'plots', id: 'review-plots' });
  const zoomNote = h('span', { class: 'hint', id: 'zoom-note' }, 'Drag across a plot to zoom.');
  const resetZoom = h('button', { type: 'button', class: 'secondary small', hidden: true }, 'Whole session');
  const duration = s.sample_count / s.tick_hz;
  main.append(
    h('div', { class: 'page-head' },
      h('h1', {}, `Session ${s.id} `, h('span', { class: 'muted' }, `${s.mode}${s.settings?.record_reference ? ' (reference)' : ''}`)),
      h('a', { class: 'button secondary', href: `/api/sessions/${s.id}/samples.csv`, download: `session-${s.id}.csv`, id: 'export-csv' }, 'Export CSV'),
      h('a', { class: 'button secondary', href: `/api/sessions/${s.id}/recording.rrd`, download: `session-${s.id}.rrd`, id: 'export-rrd' }, 'Export .rrd (Rerun)')),
    h('section', { class: 'card' },
      h('dl', { class: 'facts' },
        h('dt', {}, 'Patient'), h('dd', {}, patient ? h('a', { href: `#/patients/${patient.id}` }, `${patient.name} (${patient.identifier})`) : '–'),
        h('dt', {}, 'Started'), h('dd', {}, when(s.started_at)),
        h('dt', {}, 'Length'), h('dd', {}, `${number(duration, 1)} s (${s.sample_count} samples at ${number(s.tick_hz, 0)} Hz${s.dropped_samples ? `, ${s.dropped_samples} dropped` : ''})`),
        h('dt', {}, 'Outcome'), h('dd', { id: 'outcome' }, s.outcome ? OUTCOMES[s.outcome] ?? s.outcome : 'recording…', s.stop_cause ? `: ${s.stop_cause}` : ''),
        h('dt', {}, 'Settings'), h('dd', {}, settingsText(s.settings)))),
    h('section', { class: 'card' }, h('h2', {}, 'Metrics'), metricsTable([s])),
    notesForm(s, app),
    h('section', { class: 'card' }, h('div', { class: 'live-head' }, h('h2', {}, 'Plots'), zoomNote, resetZoom), plots));

  if (!s.sample_count) {
    plots.append(h('p', { class: 'empty' }, 'No samples recorded.'));
    return;
  }
  const layout = reviewLayout(s, 1);
  let charts = [];
  const show = async (from, to) => {
    const window = await fetchWindow(s.id, layout, from, to);
    if (!charts.length) {
      charts = layout.map((plot) => staticChart(plots, plot, windowToColumns(window, plot), { onZoom: show }));
    } else {
      layout.forEach((plot, i) => charts[i].setData(windowToColumns(window, plot)));
    }
    const zoomed = from !== undefined;
    resetZoom.hidden = !zoomed;
    zoomNote.textContent = zoomed
      ? `${number(from, 2)} s to ${number(to, 2)} s · ${window.samples} samples${window.decimated ? ', min/max per pixel' : ', every sample'}`
      : `Whole session · ${window.samples} samples${window.decimated ? ', min/max per pixel' : ''} · drag to zoom`;
    plots.dataset.points = String(window.t_s.length);
  };
  resetZoom.addEventListener('click', () => show());
  await show();
  return () => charts.forEach((c) => c.destroy());
}

export function settingsText(settings) {
  if (!settings) return '–';
  const parts = [];
  if (settings.controller) parts.push(`controller ${settings.controller.kind ?? settings.controller}`);
  if (settings.repetitions) parts.push(`${settings.repetitions} repetition(s)`);
  if (settings.speed) parts.push(`speed ${settings.speed}×`);
  if (settings.tracks_reference) parts.push('tracking the reference torque');
  if (settings.record_reference) parts.push('recording the reference torque');
  if (settings.support) parts.push(settings.support.unit === 'percent_body_weight' ? `support ${settings.support.percent}% body weight` : `support ${settings.support.force_n} N`);
  if (settings.pattern) parts.push(`pattern ${String(settings.pattern.kind).replaceAll('_', ' ')}`);
  return parts.join(' · ') || '–';
}

// Per joint where the metric is per joint; sessions side by side when comparing.
export function metricsTable(all) {
  const sessions = all.filter((s) => s.metrics);
  const missing = all.filter((s) => !s.metrics).map((s) => `session ${s.id}`);
  const note = missing.length
    ? h('p', { class: 'empty' }, `No metrics for ${missing.join(' and ')}: ${all.length > 1 ? 'it is still recording or' : 'the session is still recording or'} has no samples in its mode.`)
    : null;
  if (!sessions.length) return note;
  return h('div', {}, metricsOf(sessions), note);
}

function metricsOf(sessions) {
  const ms = sessions.map((s) => s.metrics);
  const limb = ms[0].device === 'limb3';
  const parts = limb ? JOINTS : [''];
  const head = h('thead', {},
    sessions.length > 1 ? h('tr', {}, h('th', {}, ''), sessions.map((s) => h('th', { colspan: parts.length, scope: 'colgroup' }, `Session ${s.id}`))) : null,
    limb ? h('tr', {}, h('th', {}, 'Metric'), sessions.map(() => parts.map((j) => h('th', { scope: 'col' }, j)))) : null);
  // `f(m)` gives one value per joint (an array) or one for the whole session.
  const row = (label, f) => h('tr', {}, h('th', { scope: 'row' }, label), ms.map((m) => {
    const v = f(m);
    return Array.isArray(v) ? v.map((x) => h('td', {}, x)) : h('td', { colspan: parts.length }, v);
  }));
  const perJoint = (values, scale = 1) => values.map((v) => sig(v * scale));
  const rows = limb
    ? [
      row('ISE (rad²·s)', (m) => perJoint(m.ise_rad2_s)),
      row('RMS error (°)', (m) => perJoint(m.rms_error_rad, DEG)),
      row('Peak error (°)', (m) => perJoint(m.peak_error_rad, DEG)),
      row('Peak torque (N m)', (m) => perJoint(m.peak_torque_nm)),
      row('Peak torque error vs reference (N m)', (m) => (m.peak_torque_error_nm ? perJoint(m.peak_torque_error_nm) : 'no reference')),
      row('Peak interaction force (N)', (m) => sig(m.peak_interaction_force_n)),
    ]
    : [
      row('Passive ISE (m²·s)', (m) => sig(m.passive_ise_m2_s)),
      row('Passive RMS error (mm)', (m) => sig(m.passive_rms_error_m * 1e3)),
      row('Passive peak error (mm)', (m) => sig(m.passive_peak_error_m * 1e3)),
      row('Active RMS error (°)', (m) => sig(m.active_rms_error_rad * DEG)),
      row('Mean support force (N)', (m) => sig(m.mean_support_force_n)),
      row('Peak support force (N)', (m) => sig(m.peak_support_force_n)),
    ];
  return h('table', { class: 'table metrics', id: 'metrics' }, head, h('tbody', {}, rows));
}

// Three significant digits; small values (an ISE of 1e-6 rad²·s) in exponent form.
function sig(v) {
  if (v === null || v === undefined || !Number.isFinite(v)) return '–';
  if (v !== 0 && Math.abs(v) < 0.01) return v.toExponential(2);
  return Number(v.toPrecision(3)).toString();
}

function notesForm(s, app) {
  const form = h('form', { class: 'card', novalidate: true },
    h('h2', {}, 'Notes'),
    field('Therapist\'s notes', 'notes', { tag: 'textarea', value: s.notes, disabled: !app.canOperate() }),
    h('p', { class: 'form-error', role: 'alert' }),
    app.canOperate() ? h('button', { type: 'submit', class: 'secondary' }, 'Save notes') : null);
  form.addEventListener('submit', async (e) => {
    e.preventDefault();
    clearErrors(form);
    try {
      await put(`/api/sessions/${s.id}/notes`, { notes: form.elements.namedItem('notes').value });
      notify('Notes saved.');
    } catch (err) {
      showError(form, err);
    }
  });
  return form;
}
