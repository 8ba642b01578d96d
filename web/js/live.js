// One WebSocket per tab (`/api/ws`): live frames for the plots, engine events, the device's
// status once a second, and the holder's heartbeat. It reconnects on its own; the engine
// pauses a Run when heartbeats stop, so a closed laptop lid cannot leave the robot moving.

const HEARTBEAT_MS = 150; // the engine's watchdog allows 0.5 s of silence
const RECONNECT_MS = 1000;

export class LiveSocket {
  constructor() {
    this.handlers = new Map();
    this.subscription = null;
    this.heartbeat = false;
    this.socket = null;
    this.closed = false;
    this.hello = null;
    this.connect();
    this.timer = setInterval(() => this.beat(), HEARTBEAT_MS);
  }

  on(type, fn) {
    if (!this.handlers.has(type)) this.handlers.set(type, new Set());
    this.handlers.get(type).add(fn);
    return () => this.handlers.get(type)?.delete(fn);
  }

  emit(type, message) {
    for (const fn of this.handlers.get(type) ?? []) fn(message);
  }

  get open() {
    return this.socket?.readyState === WebSocket.OPEN;
  }

  connect() {
    const url = `${location.protocol === 'https:' ? 'wss' : 'ws'}://${location.host}/api/ws`;
    const socket = new WebSocket(url);
    this.socket = socket;
    socket.addEventListener('open', () => this.emit('connection', { open: true }));
    socket.addEventListener('message', (m) => {
      let message;
      try {
        message = JSON.parse(m.data);
      } catch {
        return;
      }
      if (message.type === 'hello') {
        this.hello = message;
        if (this.subscription) this.send({ type: 'subscribe', ...this.subscription });
      }
      this.emit(message.type, message);
    });
    socket.addEventListener('close', () => {
      this.emit('connection', { open: false });
      if (!this.closed) setTimeout(() => this.connect(), RECONNECT_MS);
    });
  }

  send(message) {
    if (this.open) this.socket.send(JSON.stringify(message));
  }

  subscribe(subscription) {
    this.subscription = subscription;
    this.send({ type: 'subscribe', ...subscription });
  }

  unsubscribe() {
    this.subscription = null;
    this.send({ type: 'unsubscribe' });
  }

  // Sent while this user holds the device.
  setHeartbeat(on) {
    this.heartbeat = on;
  }

  beat() {
    if (!this.heartbeat) return;
    if (this.open) {
      this.send({ type: 'command', command: 'heartbeat' });
    } else {
      // Between reconnects the REST route keeps the watchdog fed.
      fetch('/api/device/heartbeat', { method: 'POST', credentials: 'same-origin' }).catch(() => {});
    }
  }

  close() {
    this.closed = true;
    clearInterval(this.timer);
    this.socket?.close();
  }
}
