// Two sessions overlaid on one time axis, each from its own start (e.g. the unloaded
// reference Run against a loaded one), with their metrics side by side.

import { get } from '../api.js';
import { h } from '../dom.js';
import { staticChart, windowToColumns, joinColumns } from '../plots.js';
import { fetchWindow, reviewLayout, metricsTable, settingsText } from './review.js';

export async function render(main, params) {
  const [a, b] = await Promise.all([get(`/api/sessions/${params.a}`), get(`/api/sessions/${params.b}`)]);
  const head = h('div', { class: 'page-head' }, h('h1', {}, `Session ${a.id} against ${b.id}`));
  main.append(head);
  if (a.device !== b.device) {
    main.append(h('p', { class: 'form-error' }, 'These sessions are from different devices: nothing to overlay.'));
    return;
  }
  const plots = h('div', { class: 'plots', id: 'compare-plots' });
  main.append(
    h('section', { class: 'card' },
      h('ul', { class: 'plain' },
        h('li', {}, h('a', { href: `#/sessions/${a.id}` }, `Session ${a.id}`), ` (solid): ${a.mode}, ${settingsText(a.settings)}`),
        h('li', {}, h('a', { href: `#/sessions/${b.id}` }, `Session ${b.id}`), ` (pale): ${b.mode}, ${settingsText(b.settings)}`))),
    h('section', { class: 'card' }, h('h2', {}, 'Metrics'), metricsTable([a, b])),
    h('section', { class: 'card' }, h('h2', {}, 'Overlaid'), plots));
  // Plot what both have; the set-points are left out, the actual motions are compared.
  const have = new Set(b.channels);
  const layout = reviewLayout(a, 1)
    .map((p) => ({ ...p, series: p.series.filter(([name]) => have.has(name) && !/_set$|\/x_d$|\/phi_d$/.test(name)) }))
    .filter((p) => p.series.length);
  const [wa, wb] = await Promise.all([fetchWindow(a.id, layout, undefined, undefined), fetchWindow(b.id, layout, undefined, undefined)]);
  const charts = layout.map((plot) => {
    const joined = joinColumns(windowToColumns(wa, plot), windowToColumns(wb, plot));
    const n = plot.series.length;
    // [t, a1..an, b1..bn] → [t, a1, b1, a2, b2, ...]: one colour per signal, B pale.
    const columns = [joined[0], ...plot.series.flatMap((_, i) => [joined[1 + i], joined[1 + n + i]])];
    const overlaid = {
      ...plot,
      title: `${plot.name}: session ${a.id} solid, ${b.id} pale`,
      pairs: true,
      series: plot.series.flatMap(([name, label, scale]) => [[name, `${a.id}: ${label}`, scale, false], [name, `${b.id}: ${label}`, scale, true]]),
    };
    return staticChart(plots, overlaid, columns);
  });
  return () => charts.forEach((c) => c.destroy());
}
