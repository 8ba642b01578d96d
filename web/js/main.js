// The console's shell: who is logged in, the hash router, the device's state shared by every
// view, the alarm banner and the stop button that is always on screen (Esc).

import { get, post, onUnauthorized, ApiError } from './api.js';
import { h, clear, notify, confirmDialog } from './dom.js';
import { LiveSocket } from './live.js';
import { modeName, REFUSALS } from './words.js';
import * as login from './views/login.js';
import * as patients from './views/patients.js';
import * as patient from './views/patient.js';
import * as device from './views/device.js';
import * as sessions from './views/sessions.js';
import * as review from './views/review.js';
import * as compare from './views/compare.js';

const ROUTES = [
  [/^#\/login$/, login, () => ({})],
  [/^#\/patients$/, patients, () => ({})],
  [/^#\/patients\/new$/, patient, () => ({ id: null, edit: true })],
  [/^#\/patients\/(\d+)$/, patient, (m) => ({ id: Number(m[1]) })],
  [/^#\/patients\/(\d+)\/edit$/, patient, (m) => ({ id: Number(m[1]), edit: true })],
  [/^#\/device$/, device, () => ({})],
  [/^#\/sessions$/, sessions, () => ({})],
  [/^#\/sessions\/(\d+)$/, review, (m) => ({ id: Number(m[1]) })],
  [/^#\/compare\/(\d+)\/(\d+)$/, compare, (m) => ({ a: Number(m[1]), b: Number(m[2]) })],
];

// What every view can reach.
export const app = {
  user: null,
  device: null,
  live: null,
  deviceReads: 0,
  deviceListeners: new Set(),

  onDevice(fn) {
    this.deviceListeners.add(fn);
    if (this.device) fn(this.device);
    return () => this.deviceListeners.delete(fn);
  },

  setDevice(status) {
    this.device = status;
    // The holder's console says it is alive on every page, in every mode: a Run started
    // from here is never paused by the watchdog for want of the first heartbeat, and stops
    // within 0.5 s when this tab dies.
    this.live?.setHeartbeat(this.holdsDevice());
    for (const fn of this.deviceListeners) fn(status);
    renderDeviceChrome();
  },

  async refreshDevice() {
    // Answers can overtake each other: only the newest request's answer counts.
    const mine = ++this.deviceReads;
    try {
      const status = await get('/api/device');
      if (mine === this.deviceReads) this.setDevice(status);
    } catch (e) {
      if (!(e instanceof ApiError) || e.status !== 401) notify(e.message, 'error');
    }
  },

  holdsDevice() {
    return Boolean(this.user && this.device?.holder?.user_id === this.user.id);
  },

  canOperate() {
    return this.user && this.user.role !== 'reviewer';
  },

  async loggedIn(user) {
    this.user = user;
    document.getElementById('top').hidden = false;
    clear(document.getElementById('who'),
      h('span', { class: 'user', title: 'Logged in' }, user.display_name || user.username),
      h('span', { class: `role role-${user.role}` }, user.role),
      h('button', { type: 'button', class: 'secondary small', onclick: logout }, 'Log out'));
    this.live?.close();
    this.live = new LiveSocket();
    this.live.on('status', (m) => {
      if (!this.device) return;
      // A new mode brings a new holder, session or stop cause: read the whole status.
      if (JSON.stringify(m.mode) !== JSON.stringify(this.device.mode)) this.refreshDevice();
      else this.setDevice({ ...this.device, engine: m.engine ?? this.device.engine });
    });
    this.live.on('event', (m) => {
      if (m.event?.event === 'refused') notify(`The device refused: ${REFUSALS[m.event.reason] ?? m.event.reason}`, 'error');
      else this.refreshDevice();
    });
    this.live.on('device', () => this.refreshDevice());
    this.live.on('session', (m) => {
      this.refreshDevice();
      if (m.notice?.kind === 'write_failed') notify('Recording to the database failed: the session is not complete.', 'error');
    });
    this.live.on('connection', ({ open }) => {
      document.body.classList.toggle('offline', !open);
      if (open) this.refreshDevice();
    });
    await this.refreshDevice();
  },

  loggedOut() {
    this.user = null;
    this.device = null;
    this.live?.close();
    this.live = null;
    document.getElementById('top').hidden = true;
    document.getElementById('alarm').hidden = true;
  },
};

async function logout() {
  try {
    await post('/api/auth/logout');
  } catch {
    // Logged out on the server or not, this tab forgets the user.
  }
  app.loggedOut();
  location.hash = '#/login';
}

// Rebuilt only when what it shows changes: the status arrives every second, and a button
// replaced under the pointer would swallow the click.
let chromeKey = '';

function renderDeviceChrome() {
  const d = app.device;
  const key = JSON.stringify([d?.device, d?.mode, d?.holder, d?.stop_reason, app.user?.id, app.canOperate()]);
  if (key === chromeKey) return;
  chromeKey = key;
  const chip = document.getElementById('device-chip');
  const alarm = document.getElementById('alarm');
  if (!d) {
    clear(chip);
    alarm.hidden = true;
    return;
  }
  const mode = d.mode?.mode ?? 'unknown';
  chip.className = `chip mode-${mode}`;
  clear(chip,
    h('span', { class: 'device-kind' }, d.device === 'bws' ? 'BWS unit' : 'Limb robot'),
    h('strong', { class: 'mode', dataset: { mode } }, modeName(d.mode)),
    d.holder ? h('span', { class: 'holder' }, `held by ${d.holder.username}`) : h('span', { class: 'holder' }, 'free'));
  const stop = document.getElementById('stop');
  stop.disabled = !app.canOperate();
  if (mode === 'protective_stop') {
    alarm.hidden = false;
    clear(alarm,
      h('strong', {}, 'Protective stop:'),
      h('span', { class: 'cause', id: 'stop-cause' }, `${d.stop_reason ?? 'the supervisor stopped the device'}.`),
      h('span', {}, 'The drives are in their safe state.'),
      app.holdsDevice()
        ? h('button', { type: 'button', class: 'danger', id: 'reset-stop', onclick: resetStop }, 'Reset…')
        : h('span', {}, d.holder ? `${d.holder.username} can reset it.` : 'Claim the device on the Device page to reset it.'));
  } else {
    alarm.hidden = true;
  }
}

async function resetStop() {
  const ok = await confirmDialog('Reset the protective stop?',
    `Cause: ${app.device?.stop_reason ?? 'unknown'}. Reset only after the cause is dealt with and the patient is safe.`,
    'Reset');
  if (!ok) return;
  try {
    app.setDevice(await post('/api/device/reset'));
    notify('Protective stop cleared.');
  } catch (e) {
    notify(e.message, 'error');
  }
}

// The holder ends the activity normally; anyone else (or a failed stop) pulls the e-stop.
export async function stopDevice() {
  if (!app.canOperate()) return;
  const button = document.getElementById('stop');
  button.classList.add('pressed');
  try {
    if (app.holdsDevice()) {
      try {
        app.setDevice(await post('/api/device/stop'));
        notify('Stopped.');
        return;
      } catch (e) {
        // Nothing to stop; any other failure (lost claim, no answer) falls through to the e-stop.
        if (e.status === 409 && ['idle', 'protective_stop'].includes(app.device?.mode?.mode)) return;
      }
    }
    app.setDevice(await post('/api/device/estop'));
    notify('Emergency stop: the drives are off.', 'error');
  } catch (e) {
    notify(`Stop failed: ${e.message}. Use the device's hardware stop.`, 'error');
  } finally {
    button.classList.remove('pressed');
  }
}

let cleanup = null;
let routing = 0;

async function route() {
  const full = location.hash || '#/patients';
  const [hash, search = ''] = full.split('?');
  if (!app.user && hash !== '#/login') {
    sessionStorage.setItem('after-login', full);
    location.hash = '#/login';
    return;
  }
  const found = ROUTES.map(([re, view, params]) => [hash.match(re), view, params]).find(([m]) => m);
  const main = document.getElementById('main');
  const mine = ++routing;
  if (cleanup) {
    cleanup();
    cleanup = null;
  }
  for (const a of document.querySelectorAll('[data-nav]')) {
    a.toggleAttribute('aria-current', hash.startsWith(`#/${a.dataset.nav}`) || (a.dataset.nav === 'sessions' && hash.startsWith('#/compare')));
  }
  clear(main);
  if (!found) {
    clear(main, h('h1', {}, 'Not found'), h('p', {}, h('a', { href: '#/patients' }, 'Back to patients')));
    return;
  }
  const [m, view, params] = found;
  try {
    const done = await view.render(main, { ...params(m), query: new URLSearchParams(search) }, app);
    if (mine === routing) cleanup = done ?? null;
    else done?.();
  } catch (e) {
    if (mine !== routing) return;
    clear(main, h('h1', {}, 'Something went wrong'), h('p', { class: 'form-error' }, e.message));
  }
}

async function start() {
  onUnauthorized(() => {
    if (app.user) {
      app.loggedOut();
      notify('Your session ended: log in again.', 'error');
      location.hash = '#/login';
    }
  });
  document.getElementById('stop').addEventListener('click', stopDevice);
  // The sticky header's height (it wraps on a tablet) keeps scrolled-to controls clear of it.
  new ResizeObserver(([entry]) => {
    document.documentElement.style.setProperty('--header-height', `${Math.ceil(entry.target.getBoundingClientRect().height)}px`);
  }).observe(document.getElementById('top'));
  document.addEventListener('keydown', (e) => {
    // Esc stops from anywhere; a dialog's own Esc (cancel) comes first.
    if (e.key === 'Escape' && app.user && !document.querySelector('dialog[open]')) {
      e.preventDefault();
      stopDevice();
    }
  });
  try {
    const me = await get('/api/auth/me');
    await app.loggedIn(me.user);
  } catch {
    app.loggedOut();
  }
  window.addEventListener('hashchange', route);
  await route();
}

start();
