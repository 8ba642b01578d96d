// Building the DOM without innerHTML: every text goes through textContent, so nothing a user
// typed (a patient's name, a note) can become markup.

export function h(tag, attrs = {}, ...children) {
  const el = document.createElement(tag);
  for (const [key, value] of Object.entries(attrs ?? {})) {
    if (value === undefined || value === null || value === false || key === 'value') continue;
    if (key.startsWith('on') && typeof value === 'function') {
      el.addEventListener(key.slice(2), value);
    } else if (key === 'class') {
      el.className = value;
    } else if (key === 'dataset') {
      Object.assign(el.dataset, value);
    } else if (key in el && typeof value !== 'string') {
      el[key] = value;
    } else {
      el.setAttribute(key, value === true ? '' : value);
    }
  }
  append(el, children);
  // After the children: a select's value needs its options, a textarea's is its content.
  if (attrs?.value !== undefined && attrs.value !== null) el.value = attrs.value;
  return el;
}

function append(el, children) {
  for (const child of children.flat(Infinity)) {
    if (child === null || child === undefined || child === false) continue;
    el.append(child instanceof Node ? child : document.createTextNode(String(child)));
  }
}

export function clear(el, ...children) {
  el.replaceChildren();
  append(el, children);
  return el;
}

// A labelled input. `name` is the API's field path (e.g. `limits.joint_min_rad[1]`), so an
// error naming that field lands beside it.
export function field(label, name, attrs = {}, hint) {
  const id = `f-${name.replace(/[^a-z0-9]/gi, '-')}-${Math.random().toString(36).slice(2, 7)}`;
  const control = attrs.tag === 'select'
    ? h('select', { id, name, ...without(attrs, 'tag', 'options') },
      (attrs.options ?? []).map(([value, text]) => h('option', { value }, text)))
    : attrs.tag === 'textarea'
      ? h('textarea', { id, name, rows: 3, ...without(attrs, 'tag') })
      : h('input', { id, name, ...attrs });
  const error = h('span', { class: 'field-error', id: `${id}-error`, role: 'alert' });
  control.setAttribute('aria-describedby', `${id}-error`);
  return h('div', { class: 'field' },
    h('label', { for: id }, label), control,
    hint ? h('span', { class: 'hint' }, hint) : null, error);
}

function without(attrs, ...keys) {
  const copy = { ...attrs };
  for (const k of keys) delete copy[k];
  return copy;
}

export function clearErrors(form) {
  for (const el of form.querySelectorAll('.field-error, .form-error')) el.textContent = '';
  for (const el of form.querySelectorAll('[aria-invalid]')) el.removeAttribute('aria-invalid');
}

// Shows an API error beside the field it names; falls back to the nearest field of the path
// (`limits.joint_min_rad[1]` → `limits.joint_min_rad` → `limits`), then to the form itself.
export function showError(form, error) {
  clearErrors(form);
  let path = error.field;
  while (path) {
    const control = form.querySelector(`[name="${CSS.escape(path)}"]`);
    if (control) {
      control.setAttribute('aria-invalid', 'true');
      const slot = control.closest('.field')?.querySelector('.field-error');
      if (slot) {
        slot.textContent = error.message;
        control.focus();
        return;
      }
    }
    path = path.replace(/(\[\d+\]|\.[^.[\]]+)$/, '');
    if (!/[.[]/.test(path) && !form.querySelector(`[name="${CSS.escape(path)}"]`)) break;
  }
  const general = form.querySelector('.form-error');
  if (general) general.textContent = error.message;
}

export function number(value, digits = 2) {
  return value === null || value === undefined || Number.isNaN(value)
    ? '–'
    : Number(value).toFixed(digits);
}

export const deg = (rad) => (rad * 180) / Math.PI;
export const rad = (degrees) => (degrees * Math.PI) / 180;

export function when(iso) {
  if (!iso) return '–';
  const d = new Date(iso);
  return d.toLocaleString(undefined, { dateStyle: 'medium', timeStyle: 'short' });
}

// A toast for outcomes that belong to no form (a command refused, a connection lost).
export function notify(message, kind = 'info') {
  const area = document.getElementById('notices');
  const note = h('div', { class: `notice ${kind}`, role: kind === 'error' ? 'alert' : 'status' }, message);
  area.append(note);
  setTimeout(() => note.remove(), kind === 'error' ? 8000 : 4000);
}

// A modal question; resolves true when confirmed. Uses <dialog> so focus and Escape behave.
export function confirmDialog(title, text, confirmLabel) {
  return new Promise((resolve) => {
    const dialog = h('dialog', { class: 'confirm', 'aria-labelledby': 'confirm-title' },
      h('h2', { id: 'confirm-title' }, title),
      h('p', {}, text),
      h('div', { class: 'actions' },
        h('button', { type: 'button', class: 'secondary', value: 'cancel', onclick: () => dialog.close('cancel') }, 'Cancel'),
        h('button', { type: 'button', class: 'danger', value: 'ok', onclick: () => dialog.close('ok') }, confirmLabel)));
    dialog.addEventListener('close', () => {
      resolve(dialog.returnValue === 'ok');
      dialog.remove();
    });
    document.body.append(dialog);
    dialog.showModal();
  });
}
