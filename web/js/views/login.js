import { post } from '../api.js';
import { h, field, showError, clearErrors } from '../dom.js';

export async function render(main, _params, app) {
  if (app.user) {
    location.hash = '#/patients';
    return;
  }
  const form = h('form', { class: 'card login', novalidate: true },
    h('h1', {}, 'rehab-console'),
    h('p', { class: 'lead' }, 'Log in to operate the robot and review sessions.'),
    field('Username', 'username', { autocomplete: 'username', required: true, autofocus: true }),
    field('Password', 'password', { type: 'password', autocomplete: 'current-password', required: true }),
    h('p', { class: 'form-error', role: 'alert' }),
    h('button', { type: 'submit', class: 'primary wide' }, 'Log in'),
    h('p', { class: 'hint' }, 'First start: the server printed the administrator\'s password in its terminal.'));
  form.addEventListener('submit', async (e) => {
    e.preventDefault();
    clearErrors(form);
    const data = Object.fromEntries(new FormData(form));
    const button = form.querySelector('button[type=submit]');
    button.disabled = true;
    try {
      const me = await post('/api/auth/login', { username: data.username, password: data.password });
      await app.loggedIn(me.user);
      location.hash = sessionStorage.getItem('after-login') || '#/patients';
      sessionStorage.removeItem('after-login');
    } catch (err) {
      showError(form, err.status === 401 ? { ...err, message: 'Wrong username or password.', field: null } : err);
    } finally {
      button.disabled = false;
    }
  });
  main.append(form);
}
