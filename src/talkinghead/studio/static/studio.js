// talkinghead studio: walks a speaker through a session plan, records each take with the camera
// and microphone (MediaRecorder), and uploads it to the local server. Standard APIs only, so it
// runs in Chromium and Firefox. document.body.dataset.state says what the page is doing
// (loading, ready, countdown, recording, saving, saved, error, nocamera, done).
"use strict";

const LABELS = {
  neutral: "Neutral: speak without expression",
  smile: "Smile while speaking",
  smile_after: "Speak neutrally, smile after speaking",
};
const MIME_TYPES = [
  "video/webm;codecs=vp9,opus",
  "video/webm;codecs=vp8,opus",
  "video/webm",
  "video/mp4;codecs=avc1.42E01E,mp4a.40.2",
  "video/mp4",
];
const params = new URLSearchParams(window.location.search);
const COUNTDOWN = Math.max(0, Math.min(10, Number(params.get("countdown") ?? 3) || 0));

const $ = (id) => document.getElementById(id);
let takes = [];
let index = 0;
let stream = null;
let recorder = null;
let busy = false;
let stopTimer = null;
let tick = null;

function setState(state) {
  document.body.dataset.state = state;
}

function say(message, kind = "") {
  const el = $("status");
  el.textContent = message;
  el.className = kind;
}

function cameraMessage(err) {
  const name = err && err.name;
  if (name === "NotAllowedError" || name === "SecurityError" || name === "PermissionDeniedError") {
    return "Camera and microphone permission was denied, so nothing can be recorded. Allow the camera " +
      "and the microphone for this page (the camera icon in the address bar, or the site settings), then reload.";
  }
  if (name === "NotFoundError" || name === "OverconstrainedError" || name === "DevicesNotFoundError") {
    return "No camera or microphone was found. Connect both, then reload the page.";
  }
  if (name === "NotReadableError" || name === "TrackStartError") {
    return "The camera or microphone is in use by another program. Close it, then reload the page.";
  }
  return `The camera could not be started (${name || "error"}: ${err && err.message}). Reload to try again.`;
}

function pickMimeType() {
  if (typeof MediaRecorder === "undefined") return null;
  for (const type of MIME_TYPES) {
    if (MediaRecorder.isTypeSupported(type)) return type;
  }
  return "";
}

function render() {
  const list = $("takes");
  list.replaceChildren(...takes.map((t, i) => {
    const li = document.createElement("li");
    li.textContent = t.text ? `${t.id}: ${t.text}` : `${t.id}`;
    li.dataset.id = t.id;
    li.classList.toggle("recorded", t.recorded);
    li.classList.toggle("failed", Boolean(t.failed) && !t.recorded);
    li.classList.toggle("current", i === index);
    li.addEventListener("click", () => { if (!busy) select(i); });
    return li;
  }));
  const done = takes.filter((t) => t.recorded).length;
  $("progress").textContent = `${done} of ${takes.length} takes recorded`;
  const t = takes[index];
  if (!t) return;
  $("take-title").textContent = `Take ${index + 1} of ${takes.length} (${t.id})` +
    (t.recorded ? " — recorded; record again to redo it" : "");
  const instruction = $("instruction");
  instruction.textContent = t.kind === "conversation" ? "Conversation" : LABELS[t.expression];
  instruction.className = `instruction ${t.kind === "conversation" ? "conversation" : t.expression}`;
  $("prompt").textContent = t.text || t.instruction;
  $("prompt").title = t.instruction;
  $("record").textContent = t.recorded ? "Redo take" : "Record";
  $("record").disabled = busy || !stream;
  $("prev").disabled = busy || index === 0;
  $("next").disabled = busy || index >= takes.length - 1;
  const current = list.children[index];
  if (current && current.scrollIntoView) current.scrollIntoView({ block: "nearest" });
}

function select(i) {
  index = Math.max(0, Math.min(takes.length - 1, i));
  const t = takes[index];
  if (stream) say(`${t.instruction} The recording lasts ${t.seconds} s.`);
  render();
}

function sleep(ms) {
  return new Promise((resolve) => setTimeout(resolve, ms));
}

async function countdown() {
  setState("countdown");
  for (let n = COUNTDOWN; n > 0; n--) {
    $("countdown").textContent = String(n);
    await sleep(1000);
  }
  $("countdown").textContent = "";
}

function recordFor(seconds, mimeType) {
  return new Promise((resolve, reject) => {
    const chunks = [];
    const options = mimeType ? { mimeType } : {};
    recorder = new MediaRecorder(stream, options);
    recorder.ondataavailable = (e) => { if (e.data && e.data.size > 0) chunks.push(e.data); };
    recorder.onerror = (e) => reject(e.error || new Error("the recorder failed"));
    recorder.onstop = () => {
      clearInterval(tick);
      clearTimeout(stopTimer);
      $("rec-badge").hidden = true;
      $("stop").disabled = true;
      resolve(new Blob(chunks, { type: recorder.mimeType || mimeType || "video/webm" }));
    };
    const started = performance.now();
    recorder.start(1000);
    setState("recording");
    $("rec-badge").hidden = false;
    $("stop").disabled = false;
    tick = setInterval(() => {
      $("elapsed").textContent = ((performance.now() - started) / 1000).toFixed(1);
    }, 100);
    stopTimer = setTimeout(() => { if (recorder.state !== "inactive") recorder.stop(); }, seconds * 1000);
  });
}

async function upload(take, blob) {
  setState("saving");
  say(`Saving take ${take.id}…`);
  const response = await fetch(`/api/takes/${encodeURIComponent(take.id)}`, {
    method: "POST",
    headers: { "Content-Type": blob.type || "video/webm" },
    body: blob,
  });
  let body = {};
  try { body = await response.json(); } catch (_) { body = {}; }
  if (!response.ok) {
    const detail = Array.isArray(body.detail) ? body.detail.map((d) => d.msg).join("; ") : body.detail;
    throw new Error(detail || `the server refused the take (HTTP ${response.status})`);
  }
  return body;
}

async function recordTake() {
  if (busy || !stream) return;
  const take = takes[index];
  const mimeType = pickMimeType();
  if (mimeType === null) {
    say("This browser cannot record video (no MediaRecorder). Use a current Chromium or Firefox.", "error");
    setState("error");
    return;
  }
  busy = true;
  render();
  try {
    await countdown();
    say(`Recording: ${take.instruction}`);
    const blob = await recordFor(take.seconds, mimeType);
    const saved = await upload(take, blob);
    take.recorded = true;
    take.failed = false;
    busy = false;
    say(`Saved take ${take.id} (${saved.seconds} s).`, "ok");
    setState(saved.recorded >= takes.length ? "done" : "saved");
    const next = takes.findIndex((t, i) => i > index && !t.recorded);
    index = next >= 0 ? next : index;
    render();
  } catch (err) {
    busy = false;
    take.failed = true;
    $("countdown").textContent = "";
    say(`Take ${take.id} was not saved: ${err.message} Press "${take.recorded ? "Redo take" : "Record"}" to record it again.`, "error");
    setState("error");
    render();
  }
}

function stopEarly() {
  if (recorder && recorder.state === "recording") recorder.stop();
}

async function startCamera() {
  if (!navigator.mediaDevices || !navigator.mediaDevices.getUserMedia) {
    throw Object.assign(new Error("this page needs a secure origin: open it as http://localhost:PORT/"),
      { name: "InsecureContext" });
  }
  return navigator.mediaDevices.getUserMedia({
    video: { width: { ideal: 1280 }, height: { ideal: 720 }, frameRate: { ideal: 25 } },
    audio: { echoCancellation: false, noiseSuppression: false, autoGainControl: false },
  });
}

async function main() {
  $("record").addEventListener("click", recordTake);
  $("stop").addEventListener("click", stopEarly);
  $("prev").addEventListener("click", () => select(index - 1));
  $("next").addEventListener("click", () => select(index + 1));
  document.addEventListener("keydown", (e) => {
    if (e.code === "Space" && e.target === document.body) { e.preventDefault(); recordTake(); }
  });
  try {
    const response = await fetch("/api/session");
    if (!response.ok) throw new Error(`HTTP ${response.status}`);
    const session = await response.json();
    takes = session.takes;
  } catch (err) {
    say(`The session could not be loaded (${err.message}); is the studio server running?`, "error");
    setState("error");
    return;
  }
  const first = takes.findIndex((t) => !t.recorded);
  index = first >= 0 ? first : 0;
  render();
  try {
    stream = await startCamera();
  } catch (err) {
    say(err.name === "InsecureContext" ? `The camera is unavailable: ${err.message}` : cameraMessage(err), "error");
    setState("nocamera");
    render();
    return;
  }
  $("preview").srcObject = stream;
  setState(first >= 0 ? "ready" : "done");
  select(index);
}

main();
