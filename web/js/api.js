// The REST API from the browser: same-origin fetch with the session cookie. Every failure
// becomes an ApiError carrying the server's code, message and field, so a view can put the
// message beside the field it concerns.

export class ApiError extends Error {
  constructor(status, code, message, field) {
    super(message);
    this.status = status;
    this.code = code;
    this.field = field ?? null;
  }
}

const listeners = new Set();
// Called with no argument when a request finds the session gone (401): the app shows login.
export function onUnauthorized(fn) {
  listeners.add(fn);
}

export async function api(method, path, body) {
  const init = { method, headers: { Accept: 'application/json' }, credentials: 'same-origin' };
  if (body !== undefined) {
    init.headers['Content-Type'] = 'application/json';
    init.body = JSON.stringify(body);
  }
  let response;
  try {
    response = await fetch(path, init);
  } catch {
    throw new ApiError(0, 'network', 'The server cannot be reached. Check that rehab-console is running.');
  }
  if (response.status === 204) return null;
  const text = await response.text();
  let data = null;
  try {
    data = text ? JSON.parse(text) : null;
  } catch {
    data = null;
  }
  if (!response.ok) {
    const e = data?.error ?? {};
    const error = new ApiError(response.status, e.code ?? 'http', e.message ?? `${response.status} ${response.statusText}`, e.field);
    if (response.status === 401 && !path.startsWith('/api/auth/login')) {
      for (const fn of listeners) fn();
    }
    throw error;
  }
  return data;
}

export const get = (path) => api('GET', path);
export const post = (path, body) => api('POST', path, body ?? {});
export const put = (path, body) => api('PUT', path, body);
export const patch = (path, body) => api('PATCH', path, body);
export const del = (path) => api('DELETE', path);

export function query(params) {
  const q = new URLSearchParams();
  for (const [k, v] of Object.entries(params)) if (v !== undefined && v !== null && v !== '') q.set(k, v);
  const s = q.toString();
  return s ? `?${s}` : '';
}
