import { get, query } from '../api.js';
import { h, clear, number } from '../dom.js';

export async function render(main, _params, app) {
  const list = h('div', { class: 'list' });
  const search = h('input', { type: 'search', name: 'q', placeholder: 'Search by name or record number', 'aria-label': 'Search patients' });
  main.append(
    h('div', { class: 'page-head' },
      h('h1', {}, 'Patients'),
      app.canOperate() ? h('a', { class: 'button primary', href: '#/patients/new' }, 'New patient') : null),
    h('div', { class: 'toolbar' }, search),
    list);
  let pending = 0;
  const load = async () => {
    const mine = ++pending;
    const page = await get(`/api/patients${query({ q: search.value.trim(), limit: 200 })}`);
    if (mine !== pending) return;
    if (!page.items.length) {
      clear(list, h('p', { class: 'empty' }, search.value ? 'No patient matches.' : 'No patients yet.'));
      return;
    }
    clear(list, h('table', { class: 'table' },
      h('thead', {}, h('tr', {}, h('th', {}, 'Record'), h('th', {}, 'Name'), h('th', {}, 'Born'), h('th', {}, 'Mass (kg)'), h('th', {}, 'Height (m)'))),
      h('tbody', {}, page.items.map((p) => h('tr', {},
        h('td', {}, h('a', { href: `#/patients/${p.id}` }, p.identifier)),
        h('td', {}, p.name),
        h('td', {}, p.birth_year ?? '–'),
        h('td', {}, number(p.body_mass_kg, 1)),
        h('td', {}, number(p.height_m, 2)))))),
    page.total > page.items.length ? h('p', { class: 'hint' }, `${page.items.length} of ${page.total} shown: refine the search.`) : null);
  };
  let timer;
  search.addEventListener('input', () => {
    clearTimeout(timer);
    timer = setTimeout(load, 200);
  });
  await load();
  search.focus();
}
