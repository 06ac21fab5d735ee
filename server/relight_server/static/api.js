// The service's client: one request function (XMLHttpRequest, for upload progress), the API key kept in
// sessionStorage only, problem+json turned into one readable line, a bound on requests at once.

const KEY = "relight.apiKey";

export function apiKey() {
  return sessionStorage.getItem(KEY) || "";
}

export function setApiKey(key) {
  if (key) sessionStorage.setItem(KEY, key);
  else sessionStorage.removeItem(KEY);
}

// An error the page shows as one line; `status` and `kind` (the problem type's last segment) when the
// service answered.
export class ServiceError extends Error {
  constructor(line, status = 0, kind = "") {
    super(line);
    this.status = status;
    this.kind = kind;
  }
}

export function queryString(params) {
  const q = new URLSearchParams();
  for (const [name, value] of Object.entries(params || {})) {
    if (value !== undefined && value !== null && value !== "") q.append(name, String(value));
  }
  const text = q.toString();
  return text ? "?" + text : "";
}

// The one line of a failed answer: "Title: detail" of a problem document, else the status.
async function problemLine(status, blob) {
  let text = "";
  try {
    text = await blob.text();
    const doc = JSON.parse(text);
    if (doc && doc.title) {
      const kind = String(doc.type || "").split("/").pop();
      return new ServiceError(`${doc.title}: ${doc.detail || ""}`.trim(), status, kind);
    }
  } catch (_) {
    // not a problem document: fall through
  }
  const snippet = text.replace(/\s+/g, " ").slice(0, 200);
  return new ServiceError(`The service answered ${status}${snippet ? ": " + snippet : ""}`, status);
}

// Activity listeners: (active requests, label, upload fraction or null).
const listeners = new Set();
let active = 0;

export function onActivity(fn) {
  listeners.add(fn);
}

function notify(label, fraction = null) {
  for (const fn of listeners) fn(active, label, fraction);
}

// At most `slots` requests at once (the service's worker count): the others wait here, not in its queue.
let slots = 2;
const waiting = [];

export function setConcurrency(n) {
  slots = Math.max(1, n | 0);
}

// A place among the `slots`; a request aborted while it waits here is dropped before it is sent.
async function slot(signal) {
  if (slots > 0) {
    slots -= 1;
    return;
  }
  await new Promise((resolve, reject) => {
    const entry = () => {
      signal?.removeEventListener("abort", drop);
      resolve();
    };
    const drop = () => {
      const i = waiting.indexOf(entry);
      if (i >= 0) waiting.splice(i, 1);
      reject(new DOMException("aborted", "AbortError"));
    };
    if (signal?.aborted) return drop();
    signal?.addEventListener("abort", drop, { once: true });
    waiting.push(entry);
  });
}

function release() {
  const next = waiting.shift();
  if (next) next();
  else slots += 1;
}

function send(method, url, body, signal, label) {
  return new Promise((resolve, reject) => {
    const xhr = new XMLHttpRequest();
    xhr.open(method, url);
    xhr.responseType = "blob";
    const key = apiKey();
    if (key) xhr.setRequestHeader("Authorization", "Bearer " + key);
    if (body) xhr.setRequestHeader("Content-Type", "application/octet-stream");
    if (body && body.size > 4 << 20) {
      xhr.upload.onprogress = (e) => e.lengthComputable && notify(label, e.loaded / e.total);
    }
    xhr.onload = () => resolve(xhr);
    xhr.onerror = () =>
      reject(
        new ServiceError(
          "The service did not answer (the connection failed or was closed" +
            (body ? "; an upload over the service's size limit is cut off" : "") +
            ")",
        ),
      );
    xhr.onabort = () => reject(new DOMException("aborted", "AbortError"));
    if (signal) {
      if (signal.aborted) return reject(new DOMException("aborted", "AbortError"));
      signal.addEventListener("abort", () => xhr.abort(), { once: true });
    }
    xhr.send(body || null);
  });
}

// One request. `as`: "json", "blob", "text" or "arraybuffer". Resolves {data, headers(name)}; rejects with
// a ServiceError (one line) or an AbortError. A 503 "overloaded" is retried after its Retry-After.
// `signal` drops the request while it waits for a place; once sent, it runs to its end (the service's
// work is not cut short: an answer no longer wanted is left unread) unless `abortRunning`.
export async function call(
  method,
  path,
  { params, body, as = "json", signal, label = "Working", abortRunning = false } = {},
) {
  const url = path + queryString(params);
  await slot(signal);
  if (signal?.aborted) {
    release();
    throw new DOMException("aborted", "AbortError");
  }
  active += 1;
  notify(label);
  try {
    for (let attempt = 0; ; attempt += 1) {
      const xhr = await send(method, url, body, abortRunning ? signal : null, label);
      if (xhr.status >= 200 && xhr.status < 300) {
        const blob = xhr.response;
        const read = { json: async () => JSON.parse(await blob.text()), text: () => blob.text() };
        const data = read[as] ? await read[as]() : as === "arraybuffer" ? await blob.arrayBuffer() : blob;
        return { data, headers: (name) => xhr.getResponseHeader(name) };
      }
      const error = await problemLine(xhr.status, xhr.response);
      if (error.kind === "overloaded" && attempt < 3) {
        const wait = Math.min(5, Number(xhr.getResponseHeader("Retry-After")) || 1);
        await new Promise((resolve) => setTimeout(resolve, wait * 1000));
        continue;
      }
      throw error;
    }
  } finally {
    active -= 1;
    release();
    notify(label);
  }
}
