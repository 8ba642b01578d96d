// The device panel: claim the device, calibrate, Training, Run, BWS, pause/resume/stop, and
// the live view (plots at the display's rate over a rolling window, the pose, loop health).

import { get, post, patch, query } from '../api.js';
import { h, clear, field, showError, clearErrors, number, deg, notify } from '../dom.js';
import { RollingChart, liveLayout, channelsOf, JOINTS, CUFFS } from '../plots.js';
import { PoseView } from '../pose.js';
import { modeName } from '../words.js';

const LIVE_RATE_HZ = 60;
const POINTS_PER_FRAME = 2; // min/max per bucket: 240 points/s, about 2 per pixel, every peak kept

export async function render(main, params, app) {
  const state = {
    patients: (await get(`/api/patients${query({ limit: 500 })}`)).items,
    profiles: (await get('/api/device-profiles')).items,
    patientId: Number(params.query?.get('patient')) || null,
    torqueJoint: 1,
    lastTraining: null,
  };
  const statusCard = h('section', { class: 'card status', 'aria-labelledby': 'device-h' });
  const controls = h('section', { class: 'card controls', 'aria-label': 'Controls' });
  const live = h('section', { class: 'card live', 'aria-label': 'Live view' });
  main.append(h('div', { class: 'page-head' }, h('h1', { id: 'device-h' }, 'Device')),
    h('div', { class: 'device-grid' }, h('div', { class: 'left' }, statusCard, controls), live));

  const view = new LiveView(live, app, state);
  let shownKey = '';
  let statusKey = '';
  const update = (d) => {
    // The once-a-second status changes only the loop's health; rebuild the rest (and its
    // buttons) only when it changes, so a click never lands on a replaced button.
    const nextStatusKey = JSON.stringify([d.mode, d.holder, d.session_id, d.profile_id, d.stop_reason]);
    if (nextStatusKey !== statusKey) {
      statusKey = nextStatusKey;
      renderStatus(statusCard, d, app, state);
    } else {
      const health = statusCard.querySelector('#loop-health');
      if (health) health.textContent = loopHealth(d.engine);
    }
    // Rebuild the controls only when what they offer changes, so a form being filled in
    // survives the once-a-second status.
    const key = [d.device, d.mode?.mode, d.mode?.resume_to ? Object.keys(d.mode.resume_to)[0] ?? d.mode.resume_to : '', d.holder?.user_id, d.profile_id, app.holdsDevice()].join('|');
    if (key !== shownKey) {
      shownKey = key;
      renderControls(controls, d, app, state);
    }
    view.setDevice(d.device, d.bws_drive);
  };
  const off = app.onDevice(update);
  const offSession = app.live?.on('session', (m) => {
    if (m.notice?.kind === 'session_ended' && m.notice.trajectory_id && m.notice.session_id === state.lastTraining) {
      state.savedTrajectory = m.notice.trajectory_id;
      shownKey = '';
      if (app.device) update(app.device);
    }
  });
  return () => {
    off();
    offSession?.();
    view.destroy();
  };
}

function renderStatus(card, d, app, state) {
  const mode = d.mode?.mode;
  const mine = app.holdsDevice();
  clear(card,
    h('h2', {}, d.device === 'bws' ? 'Body-weight support unit' : 'Lower-limb robot'),
    h('dl', { class: 'facts' },
      h('dt', {}, 'Profile'), h('dd', {}, d.profile_name),
      d.device === 'bws' ? [h('dt', {}, 'Drive'), h('dd', { id: 'bws-drive' }, d.bws_drive === 'speed' ? 'speed mode: the servo drive makes the torque' : 'torque from the control law')] : null,
      h('dt', {}, 'Mode'), h('dd', { class: `mode-text mode-${mode}`, id: 'device-mode', dataset: { mode } }, modeName(d.mode)),
      h('dt', {}, 'Supervisor'), h('dd', {}, mode === 'protective_stop' ? `stopped: ${d.stop_reason ?? 'unknown cause'}` : 'watching: all limits within range'),
      h('dt', {}, 'Held by'), h('dd', {}, d.holder ? `${d.holder.username}${mine ? ' (you)' : ''}` : 'nobody'),
      h('dt', {}, 'Recording'), h('dd', {}, d.session_id ? h('a', { href: `#/sessions/${d.session_id}` }, `session ${d.session_id}`) : 'no'),
      h('dt', {}, 'Loop'), h('dd', { id: 'loop-health' }, loopHealth(d.engine))),
    h('div', { class: 'actions' },
      !d.holder && app.canOperate()
        ? h('button', { type: 'button', class: 'primary', id: 'claim', onclick: () => act('/api/device/claim', app) }, 'Claim the device')
        : null,
      mine ? h('button', { type: 'button', class: 'secondary', id: 'release', disabled: !['idle', 'protective_stop'].includes(mode), onclick: () => act('/api/device/release', app) }, 'Release') : null,
      mine && mode === 'idle' && state.profiles.length > 1 ? profileChooser(d, app, state) : null,
      app.canOperate() ? h('button', { type: 'button', class: 'danger', id: 'estop', onclick: () => act('/api/device/estop', app) }, 'E-stop (latched)') : null));
}

export function loopHealth(engine) {
  const t = engine?.timing;
  if (!t || !t.ticks) return 'starting…';
  const jitter = t.jitter?.p99_us;
  const missed = t.deadline_misses ?? 0;
  const share = (100 * missed) / t.ticks;
  const dropped = engine.dropped?.samples ?? 0;
  const words = [];
  words.push(missed === 0 ? 'on time, no missed ticks' : `${missed} late ticks (${share < 0.01 ? '<0.01' : share.toFixed(2)}%)`);
  if (jitter !== undefined) words.push(`jitter ${jitter < 1000 ? `${jitter.toFixed(0)} µs` : `${(jitter / 1000).toFixed(1)} ms`} (99% of ticks)`);
  words.push(dropped ? `${dropped} samples dropped before recording` : 'no samples dropped');
  if (engine.realtime === false) words.push('not real-time priority');
  return words.join(' · ');
}

function profileChooser(d, app, state) {
  const select = h('select', { 'aria-label': 'Device profile', id: 'profile-choice' },
    state.profiles.map((p) => h('option', { value: p.id, selected: p.id === d.profile_id }, `${p.name} (${p.device})`)));
  select.addEventListener('change', () => act('/api/device/profile', app, { profile_id: Number(select.value) }));
  return h('label', { class: 'inline' }, 'Profile ', select);
}

async function act(path, app, body, form) {
  try {
    const result = await post(path, body);
    if (result?.mode) app.setDevice(result);
    else await app.refreshDevice();
    return result;
  } catch (e) {
    if (form) showError(form, e);
    else notify(e.message, 'error');
    return null;
  }
}

function renderControls(card, d, app, state) {
  clear(card);
  const mode = d.mode?.mode;
  if (!app.canOperate()) {
    card.append(h('p', { class: 'hint' }, 'Reviewers watch; therapists operate.'));
    return;
  }
  if (!app.holdsDevice()) {
    card.append(h('p', { class: 'hint' }, d.holder ? `${d.holder.username} holds the device. You can still stop it.` : 'Claim the device to operate it.'));
    return;
  }
  if (mode === 'protective_stop') {
    card.append(h('p', { class: 'hint' }, 'Protective stop: see the banner above for the cause and the reset.'));
    return;
  }
  if (['training', 'run', 'bws', 'paused'].includes(mode)) {
    card.append(runningControls(d, app));
    // The form that started it is gone: put the keyboard on the stop of what now runs.
    card.querySelector('#stop-activity')?.focus();
    return;
  }
  if (state.savedTrajectory) card.append(nameTrajectory(state));
  if (d.device === 'limb3') {
    card.append(calibration(d, app));
    if (mode === 'idle' || mode === 'calibrate') {
      card.append(trainingForm(app, state), runForm(app, state));
    }
  } else if (mode === 'idle') {
    card.append(bwsForm(app, state));
  }
}

function runningControls(d, app) {
  const mode = d.mode.mode;
  return h('div', { class: 'running' },
    h('h2', {}, modeName(d.mode)),
    h('div', { class: 'actions big' },
      mode === 'paused'
        ? h('button', { type: 'button', class: 'primary', id: 'resume', onclick: () => act('/api/device/resume', app) }, 'Resume')
        : mode !== 'training' ? h('button', { type: 'button', class: 'secondary', id: 'pause', onclick: () => act('/api/device/pause', app) }, 'Pause') : null,
      h('button', { type: 'button', class: 'danger', id: 'stop-activity', onclick: () => act('/api/device/stop', app) },
        mode === 'training' ? 'Stop and save the trajectory' : 'Stop')),
    mode === 'training' ? h('p', { class: 'hint' }, 'Move the limb through the exercise; the angles and forces are recorded.') : null);
}

function patientField(state) {
  return field('Patient', 'patient_id', {
    tag: 'select', required: true, value: state.patientId ?? '',
    options: [['', 'Choose a patient…'], ...state.patients.map((p) => [p.id, `${p.name} (${p.identifier})`])],
    onchange: (e) => { state.patientId = Number(e.target.value) || null; },
  });
}

function jointsField() {
  return h('fieldset', { class: 'joints' }, h('legend', {}, 'Joints'),
    JOINTS.map((j) => h('label', { class: 'check' }, h('input', { type: 'checkbox', name: `joint-${j}`, checked: true }), ` ${j}`)),
    h('span', { class: 'field-error', role: 'alert' }),
    h('input', { type: 'hidden', name: 'joints' }));
}

function jointsOf(form) {
  return JOINTS.map((j) => form.elements.namedItem(`joint-${j}`).checked);
}

function calibration(d, app) {
  const inCalibration = d.mode.mode === 'calibrate';
  const section = h('div', { class: 'section', id: 'calibration' }, h('h2', {}, 'Calibrate'));
  if (!inCalibration) {
    section.append(h('p', { class: 'hint' }, 'Zero the joints before the first session of the day.'),
      h('button', { type: 'button', class: 'secondary', id: 'calibrate', onclick: () => act('/api/device/calibrate', app) }, 'Enter calibration'));
    return section;
  }
  const speed = h('input', { type: 'number', id: 'jog-speed', value: 0.2, min: 0.02, max: 1, step: 0.02, 'aria-label': 'Jog speed (rad/s)' });
  const jog = (joint, sign) => {
    const send = (v) => post('/api/device/jog', { joint, speed_rad_per_s: v }).catch((e) => notify(e.message, 'error'));
    const button = h('button', { type: 'button', class: 'jog', id: `jog-${JOINTS[joint]}-${sign > 0 ? 'plus' : 'minus'}`, 'aria-label': `Jog ${JOINTS[joint]} ${sign > 0 ? 'up' : 'down'} (hold)` }, sign > 0 ? '+' : '−');
    let held = false;
    const start = () => { if (!held) { held = true; send(sign * Number(speed.value)); } };
    const end = () => { if (held) { held = false; send(0); } };
    button.addEventListener('pointerdown', start);
    for (const ev of ['pointerup', 'pointerleave', 'pointercancel', 'blur']) button.addEventListener(ev, end);
    button.addEventListener('keydown', (e) => { if (e.key === ' ' || e.key === 'Enter') { e.preventDefault(); start(); } });
    button.addEventListener('keyup', (e) => { if (e.key === ' ' || e.key === 'Enter') end(); });
    return button;
  };
  const offsets = h('p', { class: 'hint', id: 'zero-result' });
  section.append(
    h('p', { class: 'hint' }, 'Hold + or − to move a joint to its zero pose, then set zero.'),
    h('label', { class: 'inline' }, 'Speed (rad/s) ', speed),
    h('div', { class: 'jogs' }, JOINTS.map((j, i) => h('div', { class: 'jog-row' }, h('span', { class: 'joint-name' }, j), jog(i, -1), jog(i, 1)))),
    h('div', { class: 'actions' },
      h('button', {
        type: 'button', class: 'primary', id: 'set-zero',
        onclick: async () => {
          const r = await act('/api/device/zero', app);
          if (r?.offsets_rad) offsets.textContent = `Zero set: offsets ${r.offsets_rad.map((o) => `${number(deg(o), 2)}°`).join(', ')} (saved to the profile).`;
        },
      }, 'Set zero here'),
      h('button', { type: 'button', class: 'secondary', id: 'calibration-done', onclick: () => act('/api/device/stop', app) }, 'Done')),
    offsets);
  return section;
}

function trainingForm(app, state) {
  const form = h('form', { class: 'section', id: 'training-form', novalidate: true },
    h('h2', {}, 'Training'),
    h('p', { class: 'hint' }, 'The drives follow your hand; the motion is recorded as a trajectory.'),
    patientField(state), jointsField(),
    h('p', { class: 'form-error', role: 'alert' }),
    h('button', { type: 'submit', class: 'primary', id: 'start-training' }, 'Start Training'));
  form.addEventListener('submit', async (e) => {
    e.preventDefault();
    clearErrors(form);
    state.savedTrajectory = null;
    const patientId = Number(form.elements.namedItem('patient_id').value);
    if (!patientId) return showError(form, { field: 'patient_id', message: 'Choose the patient first.' });
    const started = await act('/api/device/training', app, { patient_id: patientId, joints: jointsOf(form) }, form);
    if (started?.session_id) state.lastTraining = started.session_id;
  });
  return form;
}

function nameTrajectory(state) {
  const form = h('form', { class: 'section saved', id: 'name-trajectory', novalidate: true },
    h('h2', {}, 'Trajectory saved'),
    field('Name it', 'name', { required: true, value: `Training ${new Date().toLocaleDateString()}` }),
    h('p', { class: 'form-error', role: 'alert' }),
    h('button', { type: 'submit', class: 'primary' }, 'Save name'));
  form.addEventListener('submit', async (e) => {
    e.preventDefault();
    try {
      await patch(`/api/trajectories/${state.savedTrajectory}`, { name: form.elements.namedItem('name').value.trim() });
      notify('Trajectory named.');
      state.savedTrajectory = null;
      form.remove();
    } catch (err) {
      showError(form, err);
    }
  });
  return form;
}

function runForm(app, state) {
  const trajectory = field('Trajectory', 'trajectory_id', { tag: 'select', options: [['', 'Choose the patient first']] });
  const form = h('form', { class: 'section', id: 'run-form', novalidate: true },
    h('h2', {}, 'Run'),
    h('p', { class: 'hint' }, 'The robot replays a trained trajectory. The first Run, without load, records the reference torque.'),
    patientField(state), trajectory,
    h('div', { class: 'grid3' },
      field('Controller', 'controller', { tag: 'select', options: [['pffc', 'PFFC (position/force)'], ['pid', 'PID (baseline)'], ['pd_gravity', 'PD + gravity (baseline)']] }),
      field('Repetitions', 'repetitions', { type: 'number', min: 1, max: 100, step: 1, value: 1 }),
      field('Speed (×)', 'speed', { type: 'number', min: 0.1, max: 2, step: 0.1, value: 1 })),
    jointsField(),
    h('p', { class: 'form-error', role: 'alert' }),
    h('button', { type: 'submit', class: 'primary', id: 'start-run' }, 'Start Run'));
  const select = trajectory.querySelector('select');
  const loadTrajectories = async () => {
    const pid = Number(form.elements.namedItem('patient_id').value);
    if (!pid) return;
    const page = await get(`/api/trajectories${query({ patient_id: pid, limit: 200 })}`);
    clear(select, page.items.length
      ? page.items.map((t) => h('option', { value: t.id }, `${t.name} (${number(t.duration_s, 1)} s${t.has_reference ? ', reference recorded' : ''})`))
      : h('option', { value: '' }, 'No trajectory: record one with Training'));
  };
  form.elements.namedItem('patient_id').addEventListener('change', loadTrajectories);
  loadTrajectories();
  form.addEventListener('submit', async (e) => {
    e.preventDefault();
    clearErrors(form);
    const v = (n) => form.elements.namedItem(n).value;
    if (!Number(v('patient_id'))) return showError(form, { field: 'patient_id', message: 'Choose the patient first.' });
    if (!Number(v('trajectory_id'))) return showError(form, { field: 'trajectory_id', message: 'Choose a trajectory.' });
    await act('/api/device/run', app, {
      patient_id: Number(v('patient_id')),
      trajectory_id: Number(v('trajectory_id')),
      controller: { kind: v('controller') },
      repetitions: Number(v('repetitions')),
      speed: Number(v('speed')),
      joints: jointsOf(form),
    }, form);
  });
  return form;
}

function bwsForm(app, state) {
  const form = h('form', { class: 'section', id: 'bws-form', novalidate: true },
    h('h2', {}, 'Body-weight support'),
    patientField(state),
    h('div', { class: 'grid3' },
      field('Support', 'support.value', { type: 'number', min: 0, step: 1, value: 30 }),
      field('Unit', 'support.unit', { tag: 'select', options: [['percent_body_weight', '% body weight'], ['newtons', 'N']] }),
      field('Controller', 'controller', { tag: 'select', options: [['pd_compensated', 'PD + compensation'], ['pd', 'PD (baseline)']] })),
    h('div', { class: 'grid3' },
      field('Pattern', 'pattern.kind', { tag: 'select', options: [['healthy_gait', 'Healthy gait (eq. 21)'], ['patient_gait', 'Patient gait (eq. 20)'], ['sinusoid', 'Sinusoid'], ['hold', 'Hold still']] }),
      field('Amplitude (mm)', 'pattern.amplitude_m', { type: 'number', step: 0.5, value: 5 }, 'sinusoid only'),
      field('Frequency (Hz)', 'pattern.frequency_hz', { type: 'number', step: 0.1, value: 1 }, 'sinusoid only')),
    h('p', { class: 'form-error', role: 'alert' }),
    h('button', { type: 'submit', class: 'primary', id: 'start-bws' }, 'Start support'));
  form.addEventListener('submit', async (e) => {
    e.preventDefault();
    clearErrors(form);
    const v = (n) => form.elements.namedItem(n).value;
    if (!Number(v('patient_id'))) return showError(form, { field: 'patient_id', message: 'Choose the patient first.' });
    const unit = v('support.unit');
    const amount = Number(v('support.value'));
    const kind = v('pattern.kind');
    await act('/api/device/bws', app, {
      patient_id: Number(v('patient_id')),
      support: unit === 'newtons' ? { unit, force_n: amount } : { unit, percent: amount },
      pattern: kind === 'sinusoid' ? { kind, amplitude_m: Number(v('pattern.amplitude_m')) / 1e3, frequency_hz: Number(v('pattern.frequency_hz')) } : { kind },
      controller: v('controller'),
    }, form);
  });
  return form;
}

// The live view: charts fed by the socket and drawn once per display frame.
class LiveView {
  constructor(card, app, state) {
    this.card = card;
    this.app = app;
    this.state = state;
    this.device = null;
    this.charts = [];
    this.lost = 0;
    this.droppedFrames = 0;
    this.frames = 0;
    this.drawn = 0;
    this.lastRateAt = performance.now();
    this.offFrame = app.live?.on('frame', (f) => this.onFrame(f));
    this.offHello = app.live?.on('hello', () => this.subscribe());
    this.raf = requestAnimationFrame(() => this.tick());
  }

  setDevice(device, drive) {
    if (device === this.device && drive === this.drive) return;
    this.device = device;
    this.drive = drive;
    this.build();
  }

  build() {
    for (const c of this.charts) c.destroy();
    this.charts = [];
    const torqueJoint = h('select', { 'aria-label': 'Torque plot joint', id: 'torque-joint' },
      JOINTS.map((j, i) => h('option', { value: i, selected: i === this.state.torqueJoint }, j)));
    torqueJoint.addEventListener('change', () => {
      this.state.torqueJoint = Number(torqueJoint.value);
      this.build();
    });
    this.readouts = h('div', { class: 'readouts', id: 'readouts' });
    this.health = h('p', { class: 'hint', id: 'stream-health' }, 'Waiting for data…');
    this.canvas = h('canvas', { class: 'pose', id: 'pose', 'aria-label': 'Drawing of the device\'s pose', role: 'img' });
    this.plots = h('div', { class: 'plots' });
    clear(this.card,
      h('div', { class: 'live-head' }, h('h2', {}, 'Live'), this.device === 'limb3' ? h('label', { class: 'inline' }, 'Torque plot: ', torqueJoint) : null),
      h('div', { class: 'live-top' }, this.canvas, this.readouts),
      this.health, this.plots);
    this.pose = new PoseView(this.canvas, this.device);
    this.layout = liveLayout(this.device, this.state.torqueJoint, this.drive);
    this.charts = this.layout.map((plot) => new RollingChart(this.plots, plot, { windowS: 10, pointsPerS: 2 * LIVE_RATE_HZ * POINTS_PER_FRAME }));
    this.subscribe();
  }

  subscribe() {
    if (!this.layout) return;
    const pose = this.device === 'bws' ? ['bws/x', 'bws/x_d', 'bws/support_force'] : JOINTS.flatMap((j) => [`limb3/${j}/q`, `limb3/${j}/q_set`]);
    this.channels = [...new Set([...channelsOf(this.layout), ...pose])];
    this.app.live?.subscribe({ channels: this.channels, rate_hz: LIVE_RATE_HZ, max_points: POINTS_PER_FRAME, encoding: 'json' });
  }

  onFrame(frame) {
    // Frames of the previous device's channels can arrive just after a profile change.
    const names = Object.keys(frame.series ?? frame.min ?? {});
    if (!names.some((n) => this.channels?.includes(n))) return;
    this.frames++;
    this.lost += frame.lost_ticks ?? 0;
    this.droppedFrames += frame.dropped_frames ?? 0;
    for (const c of this.charts) c.pushFrame(frame);
    const last = (name) => {
      if (frame.series) return frame.series[name]?.at(-1);
      const lo = frame.min?.[name]?.at(-1);
      const hi = frame.max?.[name]?.at(-1);
      return lo === undefined ? undefined : (lo + hi) / 2;
    };
    if (this.device === 'bws') {
      this.pose.update({ x: last('bws/x'), xSet: last('bws/x_d') });
      this.latest = { force: last('bws/support_force'), x: last('bws/x') };
    } else {
      this.pose.update({ q: JOINTS.map((j) => last(`limb3/${j}/q`)), qSet: JOINTS.map((j) => last(`limb3/${j}/q_set`)) });
      this.latest = { q: JOINTS.map((j) => last(`limb3/${j}/q`)), f: JOINTS.map((j) => last(`limb3/${j}/cuff_force`)) };
    }
  }

  tick() {
    this.raf = requestAnimationFrame(() => this.tick());
    let drew = false;
    const started = performance.now();
    for (const c of this.charts) {
      if (c.dirty) drew = true;
      c.draw();
    }
    if (!drew) return;
    this.drawn++;
    this.totalDraws = (this.totalDraws ?? 0) + 1;
    this.pose.draw();
    this.drawMs = (this.drawMs ?? 0) + performance.now() - started;
    this.plots.dataset.draws = String(this.totalDraws);
    const now = performance.now();
    if (now - this.lastRateAt >= 1000) {
      const fps = (1000 * this.drawn) / (now - this.lastRateAt);
      this.plots.dataset.drawMs = (this.drawMs / Math.max(1, this.drawn)).toFixed(1);
      this.drawMs = 0;
      this.drawn = 0;
      this.lastRateAt = now;
      this.plots.dataset.fps = fps.toFixed(0);
      this.health.textContent = `Plots ${fps.toFixed(0)} frames/s · ` + (this.lost || this.droppedFrames
        ? `this screen missed ${this.droppedFrames} frames (${this.lost} ticks) — the recording is complete`
        : 'nothing missed');
      this.renderReadouts();
    }
  }

  // Built once per device; each second only the numbers change.
  renderReadouts() {
    const l = this.latest;
    if (!l) return;
    const values = this.device === 'bws'
      ? [['Support force', `${number(l.force, 0)} N`, 'support-force'], ['Chair', `${number((l.x ?? NaN) * 1e3, 1)} mm`, 'chair']]
      : [...JOINTS.map((j, i) => [j, `${number(deg(l.q[i] ?? NaN), 1)}°`, `angle-${j}`]),
        ...CUFFS.map((c, i) => [`${c} cuff`, `${number(l.f[i], 1)} N`, `force-${c}`])];
    if (this.readouts.childElementCount !== values.length) {
      clear(this.readouts, values.map(([label, value, id]) => readout(label, value, id)));
      return;
    }
    for (const [, value, id] of values) this.readouts.querySelector(`#readout-${id}`).textContent = value;
  }

  destroy() {
    cancelAnimationFrame(this.raf);
    this.offFrame?.();
    this.offHello?.();
    this.app.live?.unsubscribe();
    for (const c of this.charts) c.destroy();
  }
}

function readout(label, value, id) {
  return h('div', { class: 'readout' }, h('span', { class: 'label' }, label), h('span', { class: 'value', id: `readout-${id}` }, value));
}
