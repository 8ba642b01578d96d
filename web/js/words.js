// The device's states and refusals in the therapist's words.

export const REFUSALS = {
  stop_latched: 'the device is in a protective stop: reset it first',
  not_idle: 'this needs the device idle',
  wrong_device: 'this device cannot do that',
  nothing_to_pause: 'nothing is running to pause',
  not_paused: 'nothing is paused',
  no_stop: 'there is no protective stop to reset',
  no_joints: 'choose at least one joint',
};

export function modeName(mode) {
  switch (mode?.mode) {
    case 'idle': return 'Idle';
    case 'calibrate': return 'Calibrating';
    case 'training': return 'Training (recording)';
    case 'run': return 'Run';
    case 'bws': return 'Body-weight support';
    case 'paused': return mode.by_watchdog ? 'Paused: the console stopped answering' : 'Paused';
    case 'protective_stop': return 'Protective stop';
    default: return mode?.mode ?? 'unknown';
  }
}

