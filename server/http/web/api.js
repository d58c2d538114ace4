// Thin client of the MOANA web API (/api/v1). A token given in the page's
// hash (#token=...) is sent as a Bearer token, and as access_token to
// EventSource, which cannot set headers.
const token = new URLSearchParams(location.hash.slice(1)).get('token');

function withToken(url) {
  if (!token) return url;
  const u = new URL(url, location.href);
  u.searchParams.set('access_token', token);
  return u.pathname + u.search;
}

export class ApiError extends Error {
  constructor(status, message) { super(message); this.status = status; }
}

// GET a JSON endpoint; throws ApiError with the server's message.
export async function get(path, params = {}) {
  const u = new URL(path, location.href);
  for (const [k, v] of Object.entries(params)) {
    if (v !== undefined && v !== null && v !== '') u.searchParams.set(k, v);
  }
  const headers = token ? { Authorization: `Bearer ${token}` } : {};
  const res = await fetch(u.pathname + u.search, { headers });
  const body = await res.json().catch(() => ({ error: res.statusText }));
  if (!res.ok || body.ok === false) throw new ApiError(res.status, body.error || res.statusText);
  return body;
}

// Every row of a paged list, following next_url (at most maxPages pages).
export async function getAll(path, params = {}, maxPages = 50) {
  let page = await get(path, params);
  const rows = [...page.rows];
  for (let i = 1; page.next && i < maxPages; ++i) {
    page = await get(path, { ...params, _next: page.next });
    rows.push(...page.rows);
  }
  return rows;
}

// Follows the live events; onUpdate gets each parsed update. Returns a
// function that stops following.
export function follow(params, onUpdate, onState) {
  const u = new URL('/api/v1/events', location.href);
  for (const [k, v] of Object.entries(params)) if (v) u.searchParams.set(k, v);
  const es = new EventSource(withToken(u.pathname + u.search));
  es.onopen = () => onState('live');
  es.onmessage = (e) => onUpdate(JSON.parse(e.data));
  es.addEventListener('behind', () => onState('behind: reloading'));
  es.addEventListener('shutdown', () => { onState('server stopped'); es.close(); });
  es.onerror = () => onState(es.readyState === EventSource.CLOSED ? 'disconnected' : 'reconnecting');
  return () => es.close();
}
