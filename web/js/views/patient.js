// A patient's page: their data and safety limits (editable), programmes, trained
// trajectories, sessions (pick two to compare) and the trend of their tracking over sessions.

import { get, post, put, patch, query } from '../api.js';
import { h, clear, field, showError, clearErrors, number, deg, rad, when, notify } from '../dom.js';
import { trendChart, JOINTS } from '../plots.js';
import { sessionTable } from './sessions.js';

const BODY = [
  ['Birth year', 'birth_year', { type: 'number', min: 1900, max: 2100, step: 1 }],
  ['Body mass (kg)', 'body_mass_kg', { type: 'number', step: 0.1 }],
  ['Height (m)', 'height_m', { type: 'number', step: 0.01 }],
  ['Thigh length (m)', 'thigh_m', { type: 'number', step: 0.005 }],
  ['Shank length (m)', 'shank_m', { type: 'number', step: 0.005 }],
  ['Foot length (m)', 'foot_m', { type: 'number', step: 0.005 }],
];

export async function render(main, params, app) {
  if (params.edit) return renderForm(main, params.id, app);
  const p = await get(`/api/patients/${params.id}`);
  const [programmes, trajectories, sessions] = await Promise.all([
    get(`/api/programmes${query({ patient_id: p.id, limit: 200 })}`),
    get(`/api/trajectories${query({ patient_id: p.id, limit: 200 })}`),
    get(`/api/sessions${query({ patient_id: p.id, limit: 200 })}`),
  ]);
  main.append(
    h('div', { class: 'page-head' },
      h('h1', {}, `${p.name} `, h('span', { class: 'muted' }, p.identifier)),
      app.canOperate() ? h('a', { class: 'button secondary', href: `#/patients/${p.id}/edit` }, 'Edit') : null,
      app.canOperate() ? h('a', { class: 'button primary', href: `#/device?patient=${p.id}` }, 'Start on the device') : null),
    h('section', { class: 'card' },
      h('h2', {}, 'Body and limits'),
      h('dl', { class: 'facts' },
        ...BODY.flatMap(([label, key]) => [h('dt', {}, label), h('dd', {}, p[key] ?? '–')]),
        ...JOINTS.flatMap((j, i) => [h('dt', {}, `${cap(j)} range`), h('dd', {}, `${number(deg(p.limits.joint_min_rad[i]), 0)}° to ${number(deg(p.limits.joint_max_rad[i]), 0)}°`)]),
        h('dt', {}, 'Cuff force limit'), h('dd', {}, `${number(p.limits.interaction_force_max_n, 0)} N`),
        h('dt', {}, 'Support force limit'), h('dd', {}, `${number(p.limits.bws_support_force_max_n, 0)} N`)),
      p.diagnosis_notes ? h('p', { class: 'notes' }, p.diagnosis_notes) : null),
    h('section', { class: 'card' },
      h('h2', {}, 'Programmes'),
      programmes.items.length
        ? h('ul', { class: 'plain' }, programmes.items.map((g) => h('li', {}, h('strong', {}, g.name), ' ', h('span', { class: 'muted' }, describeProgramme(g.settings)))))
        : h('p', { class: 'empty' }, 'No programmes.')),
    trajectoriesCard(trajectories.items, app),
    progressCard(sessions.items),
    h('section', { class: 'card' }, h('h2', {}, 'Sessions'), sessionTable(sessions.items, { compare: true })),
  );
}

function cap(s) {
  return s[0].toUpperCase() + s.slice(1);
}

export function describeProgramme(s) {
  if (s.device === 'limb3') {
    const joints = JOINTS.filter((_, i) => s.joints[i]).join(', ');
    return `limb robot · ${joints} · ${s.controller.kind} · ${s.repetitions}× at ${s.speed}× speed`;
  }
  const support = s.support?.unit === 'percent_body_weight' ? `${s.support.percent}% body weight` : `${s.support?.force_n} N`;
  return `BWS unit · ${support} · ${s.pattern?.kind?.replaceAll('_', ' ')}`;
}

function trajectoriesCard(items, app) {
  const body = h('div');
  const card = h('section', { class: 'card' }, h('h2', {}, 'Trained trajectories'), body);
  if (!items.length) {
    body.append(h('p', { class: 'empty' }, 'None yet: record one with Training on the device page.'));
    return card;
  }
  body.append(h('table', { class: 'table' },
    h('thead', {}, h('tr', {}, h('th', {}, 'Name'), h('th', {}, 'Length'), h('th', {}, 'Reference torque'), h('th', {}, 'Recorded'), h('th', {}, ''))),
    h('tbody', {}, items.map((t) => {
      const name = h('span', {}, t.name);
      const rename = app.canOperate() ? h('button', {
        type: 'button', class: 'secondary small',
        onclick: async () => {
          const next = prompt('Name of the trajectory', t.name);
          if (!next || next === t.name) return;
          try {
            const saved = await patch(`/api/trajectories/${t.id}`, { name: next });
            t.name = saved.name;
            name.textContent = saved.name;
          } catch (e) {
            notify(e.message, 'error');
          }
        },
      }, 'Rename') : null;
      return h('tr', {},
        h('td', {}, name),
        h('td', {}, `${number(t.duration_s, 1)} s`),
        h('td', {}, t.has_reference ? 'recorded' : 'not yet (the first Run records it)'),
        h('td', {}, when(t.created_at)),
        h('td', {}, rename));
    }))));
  return card;
}

// Tracking over the patient's completed Runs (limb) or BWS sessions: one point per session.
function progressCard(sessions) {
  const card = h('section', { class: 'card', id: 'progress' }, h('h2', {}, 'Progress'));
  // Stopped sessions count too: a Run cut short still shows how well the limb tracked.
  const done = sessions.filter((s) => s.metrics && ['completed', 'stopped'].includes(s.outcome)).reverse();
  const runs = done.filter((s) => s.metrics.device === 'limb3' && s.mode === 'run');
  const bws = done.filter((s) => s.metrics.device === 'bws');
  if (runs.length < 1 && bws.length < 1) {
    card.append(h('p', { class: 'empty' }, 'The trend appears after the first Run.'));
    return card;
  }
  const holder = h('div', { class: 'chart-holder' });
  card.append(holder);
  requestAnimationFrame(() => {
    if (runs.length) {
      const x = runs.map((s) => Date.parse(s.started_at) / 1000);
      trendChart(holder, 'RMS tracking error per Run', '°', JOINTS.map(cap),
        [x, ...JOINTS.map((_, j) => runs.map((s) => deg(s.metrics.rms_error_rad[j])))]);
    }
    if (bws.length) {
      const x = bws.map((s) => Date.parse(s.started_at) / 1000);
      trendChart(holder, 'BWS passive RMS error per session', 'mm', ['chair position'],
        [x, bws.map((s) => s.metrics.passive_rms_error_m * 1e3)]);
    }
  });
  return card;
}

async function renderForm(main, id, app) {
  const p = id ? await get(`/api/patients/${id}`) : null;
  const form = h('form', { class: 'card form', novalidate: true },
    h('h1', {}, p ? `Edit ${p.name}` : 'New patient'),
    h('div', { class: 'grid2' },
      field('Record number', 'identifier', { required: true, value: p?.identifier ?? '' }),
      field('Name', 'name', { required: true, value: p?.name ?? '' }),
      ...BODY.map(([label, key, attrs]) => field(label, key, { ...attrs, value: p?.[key] ?? '' }))),
    field('Diagnosis and notes', 'diagnosis_notes', { tag: 'textarea', value: p?.diagnosis_notes ?? '' }),
    p ? limitsFields(p.limits) : h('p', { class: 'hint' }, 'Safety limits start at the device\'s own; narrow them after saving.'),
    h('p', { class: 'form-error', role: 'alert' }),
    h('div', { class: 'actions' },
      h('a', { class: 'button secondary', href: p ? `#/patients/${p.id}` : '#/patients' }, 'Cancel'),
      h('button', { type: 'submit', class: 'primary' }, p ? 'Save' : 'Create patient')));
  form.addEventListener('submit', async (e) => {
    e.preventDefault();
    clearErrors(form);
    const v = (name) => form.elements.namedItem(name).value.trim();
    const optional = (name) => (v(name) === '' ? null : Number(v(name)));
    const body = {
      identifier: v('identifier'),
      name: v('name'),
      diagnosis_notes: v('diagnosis_notes'),
      ...Object.fromEntries(BODY.map(([, key]) => [key, optional(key)])),
    };
    if (p) {
      body.limits = {
        joint_min_rad: JOINTS.map((_, j) => rad(Number(v(`limits.joint_min_rad[${j}]`)))),
        joint_max_rad: JOINTS.map((_, j) => rad(Number(v(`limits.joint_max_rad[${j}]`)))),
        interaction_force_max_n: Number(v('limits.interaction_force_max_n')),
        bws_support_force_max_n: Number(v('limits.bws_support_force_max_n')),
      };
    }
    try {
      const saved = p ? await put(`/api/patients/${p.id}`, body) : await post('/api/patients', body);
      notify(p ? 'Saved.' : 'Patient created.');
      location.hash = `#/patients/${saved.id}`;
    } catch (err) {
      showError(form, err);
    }
  });
  main.append(form);
  form.querySelector('input')?.focus();
  void app;
}

function limitsFields(limits) {
  return h('fieldset', { class: 'limits' },
    h('legend', {}, 'Safety limits (the supervisor stops the device beyond them)'),
    h('div', { class: 'grid3' },
      ...JOINTS.flatMap((j, i) => [
        field(`${cap(j)} min (°)`, `limits.joint_min_rad[${i}]`, { type: 'number', step: 1, value: number(deg(limits.joint_min_rad[i]), 1) }),
        field(`${cap(j)} max (°)`, `limits.joint_max_rad[${i}]`, { type: 'number', step: 1, value: number(deg(limits.joint_max_rad[i]), 1) }),
      ]),
      field('Cuff force limit (N)', 'limits.interaction_force_max_n', { type: 'number', step: 1, value: limits.interaction_force_max_n }),
      field('Support force limit (N)', 'limits.bws_support_force_max_n', { type: 'number', step: 1, value: limits.bws_support_force_max_n })));
}
