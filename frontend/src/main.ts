// The puppetcap studio page: camera -> server (markers, joints, bone rotations) -> character;
// capture takes, find motions, use them (play, follow timing, export).
import "./style.css";
import { api, type JointState, type SearchResult, type Status, type Take } from "./api";
import { Capture } from "./capture";
import { JointsPanel } from "./joints";
import { LiveLink, type PoseMessage } from "./live";
import { MarkerOverlay } from "./overlay";
import { clipFromAnimation, clipFromTake, Player } from "./player";
import { ResultList, TakeList } from "./library";
import { SetupWizard } from "./setup";
import { CharacterView } from "./viewer";

function byId<T extends HTMLElement>(id: string): T {
  const node = document.getElementById(id);
  if (node === null) throw new Error(`page element #${id} missing`);
  return node as T;
}

const video = byId<HTMLVideoElement>("camera-video");
const video1 = byId<HTMLVideoElement>("camera-video-1");
const cameraSelect = byId<HTMLSelectElement>("camera-select");
const camera2Select = byId<HTMLSelectElement>("camera2-select");
const cameraNote = byId<HTMLElement>("camera-note");
const videoWrap = byId<HTMLElement>("video-wrap");
const resolutionSelect = byId<HTMLSelectElement>("resolution-select");
const videoMessage = byId<HTMLElement>("video-message");
const viewMessage = byId<HTMLElement>("view-message");
const viewMode = byId<HTMLElement>("view-mode");
const backLive = byId<HTMLButtonElement>("back-live");
const followTiming = byId<HTMLInputElement>("follow-timing");
const ghostToggle = byId<HTMLInputElement>("ghost-toggle");
const nowPlaying = byId<HTMLElement>("now-playing");
const exportGlb = byId<HTMLAnchorElement>("export-glb");
const exportBvh = byId<HTMLAnchorElement>("export-bvh");
const findButton = byId<HTMLButtonElement>("find-motion");
const toastEl = byId<HTMLElement>("toast");

let toastTimer = 0;
function toast(message: string, kind: "info" | "error" = "info"): void {
  toastEl.textContent = message;
  toastEl.className = `toast ${kind}`;
  toastEl.hidden = false;
  window.clearTimeout(toastTimer);
  toastTimer = window.setTimeout(() => (toastEl.hidden = true), kind === "error" ? 6000 : 3000);
}

// ---- state shared with the tests and the benchmark (read-only for them) ----
interface StudioProbe {
  status: Status | null;
  answered: () => number;
  counters: () => { sent: number; videoFrames: number; lost: number; inFlight: number };
  encodeMs: number[];
  renderMs: number[];
  fps: () => number;
  latencies: number[];
  serverTimings: Record<string, number>[];
  markerCount: number;
  /** Markers seen per camera in the last answer (camera 0's first). */
  markerCounts: number[];
  /** Cameras the page sends frames of (1 or 2). */
  cameras: () => number;
  lastFind: { clickToShownMs: number; serverMs: number } | null;
  renders: () => number;
  mode: () => string;
  lastPose: () => PoseMessage | null;
  keyframes: () => number;
  setup: SetupWizard["probe"];
  character: () => string;
  modelLoads: () => number;
  picked: () => string | null;
}
declare global {
  interface Window {
    __studio: StudioProbe;
  }
}

let stream: MediaStream | null = null;
let stream1: MediaStream | null = null;
const overlay = new MarkerOverlay(byId<HTMLCanvasElement>("overlay"));
const overlay1 = new MarkerOverlay(byId<HTMLCanvasElement>("overlay-1"));
const joints = new JointsPanel(
  byId<HTMLUListElement>("joint-list"),
  document.getElementById("puppet-schematic") as unknown as SVGSVGElement,
);
const view = new CharacterView(byId<HTMLCanvasElement>("view3d"));
const player = new Player(
  view,
  byId<HTMLInputElement>("timeline"),
  byId<HTMLButtonElement>("play"),
  byId<HTMLElement>("frame-label"),
  byId<HTMLCanvasElement>("contacts"),
);
const link = new LiveLink([video, video1]);
const takes = new TakeList(byId<HTMLUListElement>("take-list"));
const results = new ResultList(byId<HTMLUListElement>("result-list"), byId<HTMLElement>("find-info"));
const capture = new Capture(link, {
  keyframe: byId("record-keyframe"),
  record: byId("record-continuous"),
  recordLabel: byId("record-label"),
  done: byId("keyframes-done"),
  clear: byId("keyframes-clear"),
  count: byId("keyframe-count"),
  countdown: byId("countdown"),
  light: byId("rec-light"),
  lightTime: byId("rec-time"),
  name: byId("take-name"),
  videoWrap: byId("video-wrap"),
});

let mode: "live" | "take" | "result" = "live";
let pickedResult: SearchResult | null = null;
let lastPose: PoseMessage | null = null;
let modelLoads = 0;
let characterName = "";

const setup = new SetupWizard({
  link,
  stream: () => stream,
  toast,
  characterChanged: (name) => void loadCharacter(name),
  statusChanged: (reconnect) => {
    void refreshStatus();
    if (reconnect) link.reconnect();
  },
});

window.__studio = {
  status: null,
  answered: () => link.stats.answered,
  counters: () => ({
    sent: link.stats.sent,
    videoFrames: link.stats.videoFrames,
    lost: link.stats.lost,
    inFlight: link.inFlight,
  }),
  fps: () => link.stats.fps(performance.now()),
  latencies: link.stats.history,
  encodeMs: link.stats.encodeMs,
  renderMs: view.renderMs,
  serverTimings: [],
  markerCount: 0,
  markerCounts: [],
  cameras: () => link.cameras,
  lastFind: null,
  renders: () => view.renders,
  mode: () => mode,
  lastPose: () => lastPose,
  keyframes: () => capture.keyframes,
  setup: setup.probe,
  character: () => characterName,
  modelLoads: () => modelLoads,
  picked: () => pickedResult?.id ?? null,
};

async function loadCharacter(name: string): Promise<void> {
  viewMessage.hidden = false;
  viewMessage.textContent = `Loading ${name}…`;
  player.unload();
  try {
    await view.load(`${api.modelUrl}?character=${encodeURIComponent(name)}&t=${Date.now()}`);
    viewMessage.hidden = true;
    characterName = name;
    modelLoads += 1;
    byId("chip-model").textContent = `character ${name}`;
    if (lastPose && mode === "live") view.applyBones(lastPose.bones);
    if (pickedResult && mode === "result") void useResult(pickedResult);
  } catch (error) {
    viewMessage.textContent = `Could not load the character: ${String(error)}`;
  }
}

function setMode(next: typeof mode, label?: string): void {
  mode = next;
  viewMode.textContent = next === "live" ? "LIVE" : next === "take" ? "TAKE" : "RESULT";
  viewMode.dataset.mode = next;
  viewMode.title = label ?? "";
  backLive.hidden = next === "live";
  if (next === "live") {
    player.unload();
    view.resetPose();
    if (lastPose) view.applyBones(lastPose.bones);
    nowPlaying.textContent = pickedResult
      ? `Picked ${pickedResult.class} ${pickedResult.motion_id}: press play to see it again.`
      : "Pick a result to play it on the character.";
  }
}

// ---- cameras ----
// One or two cameras. The choice (device ids) is remembered in localStorage; `puppetcap studio
// --camera N[,M]` (status.cameras.requested: indices into the browser's camera list) is applied
// once per server start and then remembered too. A second camera needs the server's
// two-camera calibration (status.cameras.available == 2); without it the page says so in one
// line and stays on one camera.
const CHOICE_KEY = "puppetcap.studio.cameras";

interface CameraChoice {
  devices: string[];
  /** The server start that asked for this choice with --camera (applied once per start). */
  instance?: string;
}

function storedChoice(): CameraChoice | null {
  try {
    const raw = window.localStorage.getItem(CHOICE_KEY);
    const parsed = raw ? (JSON.parse(raw) as CameraChoice) : null;
    return parsed && Array.isArray(parsed.devices) ? parsed : null;
  } catch {
    return null;
  }
}

function rememberChoice(devices: string[], instance?: string): void {
  const previous = storedChoice();
  const choice: CameraChoice = { devices, instance: instance ?? previous?.instance };
  try {
    window.localStorage.setItem(CHOICE_KEY, JSON.stringify(choice));
  } catch {
    // private mode: not remembered
  }
}

function showCameraNote(message: string | null): void {
  cameraNote.hidden = message === null;
  cameraNote.textContent = message ?? "";
  cameraNote.title = message ?? "";
}

async function openCamera(deviceId?: string): Promise<MediaStream> {
  const [width, height] = resolutionSelect.value.split("x").map(Number);
  return navigator.mediaDevices.getUserMedia({
    audio: false,
    video: {
      width: { ideal: width },
      height: { ideal: height },
      frameRate: { ideal: 30 },
      ...(deviceId ? { deviceId: { exact: deviceId } } : {}),
    },
  });
}

async function videoDevices(): Promise<MediaDeviceInfo[]> {
  return (await navigator.mediaDevices.enumerateDevices()).filter((d) => d.kind === "videoinput");
}

function fillSelect(select: HTMLSelectElement, devices: MediaDeviceInfo[], chosen: string, none?: string): void {
  const options = devices.map((device, i) => {
    const option = document.createElement("option");
    option.value = device.deviceId;
    option.textContent = device.label || `camera ${i + 1}`;
    option.selected = device.deviceId === chosen;
    return option;
  });
  if (none !== undefined) {
    const option = document.createElement("option");
    option.value = "";
    option.textContent = none;
    option.selected = chosen === "";
    options.unshift(option);
  }
  select.replaceChildren(...options);
}

/**
 * Open camera 0 (and camera 1 if `second` names a device and the server can use two), show
 * their videos and send their frames. `second` "" means one camera.
 */
async function startCameras(first?: string, second = ""): Promise<void> {
  for (const s of [stream, stream1]) s?.getTracks().forEach((track) => track.stop());
  stream = null;
  stream1 = null;
  try {
    stream = await openCamera(first);
  } catch (error) {
    videoMessage.hidden = false;
    videoMessage.textContent = `No camera: ${error instanceof Error ? error.message : String(error)}`;
    return;
  }
  const firstId = stream.getVideoTracks()[0]?.getSettings().deviceId ?? first ?? "";
  const devices = await videoDevices();
  let secondId = second === firstId ? "" : second;
  const cameras = window.__studio.status?.cameras;
  if (secondId !== "" && cameras !== undefined && cameras.available < 2) {
    showCameraNote(cameras.message ?? "two cameras need a two-camera calibration");
    secondId = "";
  } else if (secondId !== "") {
    try {
      stream1 = await openCamera(secondId);
      showCameraNote(null);
    } catch (error) {
      showCameraNote(`second camera: ${error instanceof Error ? error.message : String(error)}`);
      secondId = "";
    }
  } else {
    showCameraNote(null);
  }
  video.srcObject = stream;
  video1.srcObject = stream1;
  const two = stream1 !== null;
  byId("cam-view-1").hidden = !two;
  videoWrap.dataset.cameras = two ? "2" : "1";
  document.querySelector("main.layout")?.classList.toggle("two-cameras", two);
  if (!two) overlay1.clear();
  const tracks = [stream, stream1]
    .map((s) => s?.getVideoTracks()[0] ?? null)
    .filter((t): t is MediaStreamTrack => t !== null);
  link.setTracks(tracks);
  await Promise.all([video.play(), two ? video1.play() : Promise.resolve()]).catch(() => undefined);
  videoMessage.hidden = true;
  fillSelect(cameraSelect, devices, firstId);
  fillSelect(camera2Select, devices, secondId, "no second camera");
  rememberChoice(two ? [firstId, secondId] : [firstId]);
}

/** The cameras at start: --camera (once per server start), else the remembered choice. */
async function initialCameras(status: Status): Promise<void> {
  const requested = status.cameras?.requested ?? null;
  const instance = status.cameras?.instance;
  const stored = storedChoice();
  if (requested !== null && requested.length > 0 && stored?.instance !== instance) {
    // device ids are known once the browser has given access to a camera
    const probe = await openCamera().catch(() => null);
    probe?.getTracks().forEach((track) => track.stop());
    const devices = await videoDevices();
    const ids = requested.map((i) => devices[i]?.deviceId);
    if (ids.some((id) => id === undefined)) {
      toast(`--camera ${requested.join(",")}: the browser lists ${devices.length} camera(s)`, "error");
    }
    await startCameras(ids[0], requested.length > 1 ? (ids[1] ?? "") : "");
    rememberChoice(link.cameras > 1 ? [ids[0] ?? "", ids[1] ?? ""] : [ids[0] ?? ""], instance);
    return;
  }
  await startCameras(stored?.devices[0], stored?.devices[1] ?? "");
}

cameraSelect.addEventListener("change", () => void startCameras(cameraSelect.value, camera2Select.value));
camera2Select.addEventListener("change", () => void startCameras(cameraSelect.value || undefined, camera2Select.value));
resolutionSelect.addEventListener(
  "change",
  () => void startCameras(cameraSelect.value || undefined, camera2Select.value),
);

// ---- live answers ----
const markerCountEl = byId<HTMLElement>("marker-count");
const markerDepthEl = byId<HTMLElement>("marker-depth");
const fpsEl = byId<HTMLElement>("fps");
const latencyEl = byId<HTMLElement>("latency");
const trackEl = byId<HTMLElement>("track-ms");
const linkDot = byId<HTMLElement>("link-dot");

link.onState = (open) => {
  linkDot.classList.toggle("on", open);
  linkDot.title = open ? "connected" : "disconnected";
};

link.onPose = (pose) => {
  lastPose = pose;
  const views = pose.views ?? [{ camera: 0, size: pose.size, markers: pose.markers }];
  const counts = views.map((v) => v.markers.length);
  window.__studio.markerCount = counts.reduce((a, b) => a + b, 0);
  window.__studio.markerCounts = counts;
  const timings = window.__studio.serverTimings;
  timings.push(pose.timings_ms);
  if (timings.length > 100000) timings.splice(0, timings.length - 100000);
  markerCountEl.textContent = String(window.__studio.markerCount);
  markerCountEl.title = counts.map((n, c) => `camera ${c}: ${n}`).join(", ");
  const depths = pose.markers.map((m) => m.position_m?.[2]).filter((z): z is number => z !== undefined);
  // "~" while the camera is not calibrated (default intrinsics: the depth is a guess)
  markerDepthEl.textContent = depths.length
    ? `${pose.metric ? "" : "~"}${Math.min(...depths).toFixed(2)} m`
    : "–";
  joints.update(pose.joints);
  const stateOf = (segment: string | null | undefined): JointState =>
    joints.stateOf(segment) ?? "observed";
  overlay.draw(views[0].markers, views[0].size, stateOf);
  if (views.length > 1) overlay1.draw(views[1].markers, views[1].size, stateOf);
  if (mode === "live") view.applyBones(pose.bones);
  capture.serverRecording(pose.recording);
  if (pose.puppet) setup.puppetProgress(pose.puppet);
};

link.onMessage = (message) => {
  if (setup.handleMessage(message)) return;
  switch (message.type) {
    case "keyframe_added":
      capture.keyframeAdded(Number(message.count));
      break;
    case "take_saved": {
      const take = message.take as Take;
      capture.takeSaved(take.mode);
      toast(`Saved take “${take.name}”`);
      takes.refresh(take.id).catch((error: unknown) => toast(String(error), "error"));
      break;
    }
    case "cameras":
      break;
    case "error":
      if (message.unpaired === true) break; // a frame of one camera without its partner: skipped
      if (message.control === "cameras" && link.cameras > 1) {
        // the server cannot use two cameras (its calibration changed): back to one
        void startCameras(cameraSelect.value || undefined, "").then(() =>
          showCameraNote(String(message.message)),
        );
        break;
      }
      toast(String(message.message), "error");
      break;
    default:
      break;
  }
};

window.setInterval(() => {
  const fps = link.stats.fps(performance.now());
  fpsEl.textContent = fps > 0 ? fps.toFixed(1) : "–";
  const rtt = link.stats.medianRtt();
  latencyEl.textContent = rtt === null ? "–" : `${Math.round(rtt)} ms`;
  const timing = lastPose?.timings_ms;
  trackEl.textContent = timing?.total !== undefined ? `${timing.total.toFixed(1)} ms` : "–";
}, 300);

capture.onBeforeCapture = () => {
  if (mode !== "live") setMode("live");
};
capture.onError = (message) => toast(message, "error");

// ---- takes ----
takes.onError = (message) => toast(message, "error");
takes.onSelect = (take) => {
  findButton.disabled = take === null;
  findButton.title = take ? `search the database with “${take.name}” (F)` : "record a take first";
};
takes.onReplay = (take) => {
  api
    .take(take.id)
    .then((detail) => {
      player.load(clipFromTake(take.name, detail.frames, take.mode === "keyframe"));
      setMode("take", take.name);
      nowPlaying.textContent = `Replaying take “${take.name}”`;
    })
    .catch((error: unknown) => toast(String(error), "error"));
};

// ---- find ----
async function find(): Promise<void> {
  const take = takes.current();
  if (take === null) return;
  const started = performance.now();
  findButton.disabled = true;
  results.searching(take);
  try {
    const answer = await api.search(take.id, window.__studio.status?.top_k ?? 5);
    results.show(answer, performance.now() - started);
    await new Promise((resolve) => requestAnimationFrame(() => requestAnimationFrame(resolve)));
    window.__studio.lastFind = {
      clickToShownMs: performance.now() - started,
      serverMs: answer.elapsed_ms,
    };
  } catch (error) {
    results.clear(error instanceof Error ? error.message : String(error));
  } finally {
    findButton.disabled = takes.current() === null;
  }
}
findButton.addEventListener("click", () => void find());

// ---- use ----
async function useResult(result: SearchResult, keepPhase = false): Promise<void> {
  pickedResult = result;
  const follow = followTiming.checked;
  nowPlaying.textContent = `Loading ${result.class} ${result.motion_id}…`;
  try {
    const animation = await api.animation(result.id, follow);
    player.load(clipFromAnimation(`${result.class} ${result.motion_id}`, animation), keepPhase);
    setMode("result", String(result.motion_id));
    nowPlaying.textContent = `${result.class} · ${result.motion_id} · frames ${result.frames[0]}–${result.frames[1]}${follow ? " · your timing" : ""}`;
    nowPlaying.title = result.description;
  } catch (error) {
    toast(error instanceof Error ? error.message : String(error), "error");
    nowPlaying.textContent = "Could not load the motion.";
    return;
  }
  followTiming.disabled = false;
  for (const [anchor, kind] of [
    [exportGlb, "glb"],
    [exportBvh, "bvh"],
  ] as const) {
    anchor.href = api.exportUrl(result.id, kind, follow);
    const stem = String(result.motion_id).replace(/[^A-Za-z0-9_.-]+/g, "_");
    anchor.download = `${stem}${follow ? "-timed" : ""}.${kind}`;
    anchor.classList.remove("disabled");
    anchor.removeAttribute("aria-disabled");
  }
}
results.onPick = (result) => void useResult(result);
followTiming.addEventListener("change", () => {
  if (pickedResult) void useResult(pickedResult, true);
});
ghostToggle.addEventListener("change", () => player.setGhost(ghostToggle.checked));
backLive.addEventListener("click", () => setMode("live"));
byId<HTMLButtonElement>("play").addEventListener("click", () => {
  // Play after going back to live replays the picked result.
  if (!player.active && pickedResult) void useResult(pickedResult);
});
for (const anchor of [exportGlb, exportBvh]) {
  anchor.addEventListener("click", (event) => {
    if (anchor.classList.contains("disabled")) event.preventDefault();
  });
}

// ---- keyboard ----
function typing(target: EventTarget | null): boolean {
  const node = target as HTMLElement | null;
  return !!node && (node.tagName === "INPUT" || node.tagName === "TEXTAREA" || node.isContentEditable);
}
document.addEventListener("keydown", (event) => {
  if (setup.isOpen) return;
  if (typing(event.target) || event.ctrlKey || event.metaKey || event.altKey) return;
  if (event.code === "Space") {
    event.preventDefault();
    if (!event.repeat) capture.keyframe();
  } else if (event.key === "r" || event.key === "R") {
    event.preventDefault();
    capture.toggleRecord();
  } else if (event.key === "f" || event.key === "F") {
    event.preventDefault();
    void find();
  } else if (event.key === "Enter" && capture.keyframes > 0) {
    event.preventDefault();
    capture.saveKeyframes();
  } else if (event.key === "p" || event.key === "P") {
    player.toggle();
  } else if (event.key === "Escape" && mode !== "live") {
    setMode("live");
  }
});
document.addEventListener("keyup", (event) => {
  // a focused button must not also take the Space as a click
  if (event.code === "Space" && !typing(event.target)) event.preventDefault();
});

// ---- start ----
async function start(): Promise<void> {
  let status: Status;
  try {
    status = await api.status();
  } catch (error) {
    toast(`Studio server not reachable: ${String(error)}`, "error");
    window.setTimeout(() => void start(), 2000);
    return;
  }
  showStatus(status);
  setup.init(status.setup);
  joints.build(status.rig.joints, status.rig.segments);
  results.clear(status.db ? "Record a take, then Find." : "No motion database loaded.");
  link.connect();
  const loading = loadCharacter(status.model.name);
  await Promise.all([
    initialCameras(status),
    loading,
    takes.refresh().catch((error: unknown) => toast(String(error), "error")),
  ]);
}

async function refreshStatus(): Promise<void> {
  try {
    const status = await api.status();
    showStatus(status);
    joints.build(status.rig.joints, status.rig.segments);
  } catch (error) {
    toast(String(error), "error");
  }
}

function showStatus(status: Status): void {
  window.__studio.status = status;
  byId("chip-rig").textContent = `rig ${status.rig.name}`;
  byId("chip-db").textContent = status.db
    ? `database ${status.db.n_motions} motions · ${(status.db.n_frames / 1000).toFixed(0)}k frames`
    : "no database";
  byId("chip-db").title = status.db?.path ?? "no motion database: Find is off";
  byId("chip-model").textContent = `character ${status.model.name}`;
  byId("chip-calib").textContent = status.camera
    ? `calibrated camera · f ${status.camera.focal_length[0].toFixed(0)} px`
    : "default camera";
  byId("chip-calib").title = status.camera
    ? `focal ${status.camera.focal_length.join(" × ")} px, centre ${status.camera.principal_point.join(", ")} px`
    : "no calibration: Set up, step 2";
}

void start();
