// Every recorded session, filtered by mode and outcome; the table is shared with the patient
// page, where two rows can be picked to compare.

import { get, query } from '../api.js';
import { h, clear, number, when, field } from '../dom.js';
import { JOINTS } from '../plots.js';

const DEG = 180 / Math.PI;

export const OUTCOMES = {
  completed: 'completed',
  stopped: 'stopped by the therapist',
  protective_stop: 'protective stop',
  interrupted: 'interrupted (server stopped)',
};

export function summary(s) {
  const m = s.metrics;
  if (!m) return s.outcome ? '–' : 'recording…';
  if (m.device === 'limb3') {
    return `RMS error ${JOINTS.map((_, j) => number(m.rms_error_rad[j] * DEG, 2)).join(' / ')}° · peak force ${number(m.peak_interaction_force_n, 1)} N`;
  }
  return `passive RMS ${number(m.passive_rms_error_m * 1e3, 2)} mm · mean support ${number(m.mean_support_force_n, 0)} N`;
}

export function sessionTable(items, { compare = false } = {}) {
  if (!items.length) return h('p', { class: 'empty' }, 'No sessions yet.');
  const picked = new Set();
  const button = h('a', { class: 'button secondary', 'aria-disabled': 'true', id: 'compare-picked' }, 'Compare the two picked');
  const refresh = () => {
    const ids = [...picked];
    const ready = ids.length === 2;
    button.setAttribute('aria-disabled', String(!ready));
    if (ready) button.href = `#/compare/${ids[0]}/${ids[1]}`;
    else button.removeAttribute('href');
  };
  const table = h('table', { class: 'table sessions' },
    h('thead', {}, h('tr', {},
      compare ? h('th', {}, h('span', { class: 'sr-only' }, 'Compare')) : null,
      h('th', {}, '#'), h('th', {}, 'Started'), h('th', {}, 'Mode'), h('th', {}, 'Outcome'), h('th', {}, 'Length'), h('th', {}, 'Result'))),
    h('tbody', {}, items.map((s) => h('tr', {},
      compare ? h('td', {}, h('input', {
        type: 'checkbox', 'aria-label': `Compare session ${s.id}`, dataset: { session: s.id },
        onchange: (e) => {
          if (e.target.checked) picked.add(s.id);
          else picked.delete(s.id);
          if (picked.size > 2) {
            const first = [...picked][0];
            picked.delete(first);
            const other = table.querySelector(`input[data-session="${first}"]`);
            if (other) other.checked = false;
          }
          refresh();
        },
      })) : null,
      h('td', {}, h('a', { href: `#/sessions/${s.id}` }, `${s.id}`)),
      h('td', {}, when(s.started_at)),
      h('td', {}, s.mode + (s.settings?.record_reference ? ' (reference)' : '')),
      h('td', { class: `outcome outcome-${s.outcome ?? 'open'}` }, s.outcome ? OUTCOMES[s.outcome] ?? s.outcome : 'recording'),
      h('td', {}, `${number(s.sample_count / s.tick_hz, 1)} s`),
      h('td', {}, summary(s))))));
  return h('div', {}, table, compare ? h('div', { class: 'actions' }, button) : null);
}

export async function render(main) {
  const list = h('div');
  const mode = field('Mode', 'mode', { tag: 'select', options: [['', 'any'], ['training', 'Training'], ['run', 'Run'], ['bws', 'BWS']] });
  const outcome = field('Outcome', 'outcome', { tag: 'select', options: [['', 'any'], ...Object.entries(OUTCOMES)] });
  const filters = h('form', { class: 'toolbar' }, mode, outcome);
  main.append(h('div', { class: 'page-head' }, h('h1', {}, 'Sessions')), filters, list);
  const load = async () => {
    const q = Object.fromEntries(new FormData(filters));
    const page = await get(`/api/sessions${query({ ...q, limit: 200 })}`);
    clear(list, sessionTable(page.items, { compare: true }));
  };
  filters.addEventListener('change', load);
  await load();
}
