// The studio server's HTTP API (docs/studio.md): typed wrappers around fetch.
// Quaternions from the server: joints (w, x, y, z); character bones three.js order (x, y, z, w).

export type JointState = "observed" | "inferred" | "predicted" | "unknown";
export type TakeMode = "keyframe" | "continuous";
export type Vec3 = [number, number, number];
export type QuatXYZW = [number, number, number, number];

export interface RigSegment {
  name: string;
  parent: string | null;
  position?: Vec3;
  direction?: Vec3;
  length?: number;
  marker_id?: number;
}

export interface Status {
  version: string;
  rig: { name: string; segments: (RigSegment | string)[]; joints: string[] };
  db: { path: string; n_motions: number; n_frames: number } | null;
  model: { name: string; bones: string[] };
  project: string;
  camera_calibrated: boolean;
  camera: CameraInfo | null;
  rig_file: string | null;
  setup: SetupState;
  top_k: number;
  cameras?: CamerasStatus;
}

/** `/api/status` `cameras`: the two-camera calibration, --camera, the cameras in use. */
export interface CamerasStatus {
  available: number;
  requested: number[] | null;
  in_use: number;
  connections: number;
  message: string | null;
  instance: string;
  second: (CameraInfo & { baseline_m: number }) | null;
}

export type StepName = "markers" | "camera" | "puppet" | "character";
export type StepState = "todo" | "done" | "skipped";

export interface SetupState {
  steps: { name: StepName; state: StepState }[];
  next: StepName | null;
  first_run: boolean;
  complete: boolean;
}

export interface CameraInfo {
  width: number;
  height: number;
  focal_length: [number, number];
  principal_point: [number, number];
}

export interface RigChoices {
  rigs: string[];
  in_use: string;
  marker_size_mm: number;
  size_range_mm: [number, number];
}

export interface CalibrationView {
  id: number;
  n_corners: number;
  corners: [number, number][];
  error_px: number | null;
}

export interface CalibrationState {
  views: CalibrationView[];
  added: number | null;
  size: [number, number] | null;
  coverage: { grid: [number, number]; cells: boolean[][]; fraction: number };
  min_views: number;
  ready: boolean;
}

export interface SolveAnswer {
  verdict: "good" | "usable" | "redo";
  reason: string;
  rms_px: number | null;
  views_used?: number;
  coverage?: number;
  camera?: CameraInfo & { distortion: number[] };
  saved?: string;
  kept_second_camera?: boolean;
}

export type MapStatus = "ok" | "doubtful" | "user" | "missing" | "unmapped";

export interface CharacterInfo {
  name: string;
  in_use: boolean;
  bones: { name: string; parent: string | null }[];
  mapping: {
    joint: string;
    bone: string | null;
    status: MapStatus;
    required: boolean;
    automatic: string | null;
  }[];
  complete: boolean;
}

/** The puppet calibration recording so far (the ``puppet`` field of a pose message). */
export interface PuppetProgress {
  rest_frames: number;
  /** Seconds from the first to the last rest frame, and the least the rest pose needs. */
  rest_s: number;
  min_rest_s: number;
  /** The puppet has left the rest pose (the moves have begun). */
  rest_ended: boolean;
  moved_frames: number;
  min_rest_frames: number;
  min_moved_frames: number;
  /** Per joint (segment name): moved frames in which it has turned from rest. */
  turned: Record<string, number>;
  min_turned_frames: number;
  /** Enough rest and moved frames: Finish may be pressed. */
  ready: boolean;
  /** Times the recording started again because the puppet moved before the rest pose was recorded. */
  restarts: number;
}

export interface PuppetAnswer {
  ok: boolean;
  message: string;
  rest_frames?: number;
  moved_frames?: number;
  segments?: { name: string; length_mm_before: number; length_mm_after: number }[];
  overlay?: { points: [number, number][]; parents: number[]; size: [number, number] } | null;
  saved?: string;
}

export interface Take {
  id: string;
  name: string;
  mode: TakeMode;
  n_frames: number;
  duration_s: number;
  created: string;
}

export interface JointPose {
  name: string;
  state: JointState;
  /** (w, x, y, z); null while the joint is unknown. */
  quaternion: [number, number, number, number] | null;
}

export interface TakeFrame {
  t: number;
  joints: JointPose[];
  bones: Record<string, QuatXYZW>;
}

export interface TakeDetail {
  take: Take;
  frames: TakeFrame[];
}

export interface SearchResult {
  id: string;
  rank: number;
  /** The database's motion id (a number for databases built by `puppetcap db build`). */
  motion_id: string | number;
  class: string;
  description: string;
  score: number;
  frames: [number, number];
  fps: number;
}

export interface SearchAnswer {
  take_id: string;
  mode: TakeMode;
  elapsed_ms: number;
  results: SearchResult[];
}

export interface Animation {
  fps: number;
  n_frames: number;
  bones: string[];
  rotations: QuatXYZW[][];
  root_positions: Vec3[];
  contacts: { left_foot: boolean[]; right_foot: boolean[] };
  ghost?: { fps: number; bones: string[]; rotations: QuatXYZW[][] } | null;
}

export class ApiError extends Error {}

async function answer<T>(response: Response, what: string): Promise<T> {
  if (!response.ok) {
    let message = `${what}: HTTP ${response.status}`;
    try {
      const payload = (await response.json()) as { error?: string };
      if (payload.error) message = payload.error;
    } catch {
      // the body was not JSON: keep the status line
    }
    throw new ApiError(message);
  }
  return (await response.json()) as T;
}

async function request<T>(method: string, path: string, body?: unknown): Promise<T> {
  const init: RequestInit = { method, headers: {} };
  if (body !== undefined) {
    init.body = JSON.stringify(body);
    init.headers = { "Content-Type": "application/json" };
  }
  const response = await fetch(path, init);
  if (!response.ok) {
    let message = `${method} ${path}: HTTP ${response.status}`;
    try {
      const payload = (await response.json()) as { error?: string };
      if (payload.error) message = payload.error;
    } catch {
      // the body was not JSON: keep the status line
    }
    throw new ApiError(message);
  }
  if (response.status === 204) return undefined as T;
  return (await response.json()) as T;
}

const enc = encodeURIComponent;

export const api = {
  status: () => request<Status>("GET", "/api/status"),
  takes: async () => (await request<{ takes: Take[] }>("GET", "/api/takes")).takes,
  take: (id: string) => request<TakeDetail>("GET", `/api/takes/${enc(id)}`),
  renameTake: (id: string, name: string) =>
    request<Take | { take: Take }>("PATCH", `/api/takes/${enc(id)}`, { name }),
  deleteTake: (id: string) => request<undefined>("DELETE", `/api/takes/${enc(id)}`),
  search: (id: string, top: number) =>
    request<SearchAnswer>("POST", `/api/takes/${enc(id)}/search`, { top }),
  animation: (resultId: string, followTiming: boolean) =>
    request<Animation>(
      "GET",
      `/api/results/${enc(resultId)}/animation?follow_timing=${followTiming ? 1 : 0}`,
    ),
  thumbnailUrl: (resultId: string) => `/api/results/${enc(resultId)}/thumbnail.gif`,
  exportUrl: (resultId: string, kind: "glb" | "bvh", followTiming: boolean) =>
    `/api/results/${enc(resultId)}/export.${kind}?follow_timing=${followTiming ? 1 : 0}`,
  modelUrl: "/api/model.glb",
  setup: () => request<SetupState>("GET", "/api/setup"),
  setStep: (step: StepName, state: StepState) =>
    request<SetupState>("POST", `/api/setup/${step}`, { state }),
  rigs: () => request<RigChoices>("GET", "/api/rigs"),
  sheetQuery: (rig: string, sizeMm: number, paper: string) =>
    `rig=${enc(rig)}&size_mm=${sizeMm}&paper=${enc(paper)}`,
  placements: (rig: string, sizeMm?: number) =>
    request<{
      rig: string;
      segments: { name: string; start: Vec3; end: Vec3 }[];
      markers: { marker_id: number; segment: string; size_mm: number; world_from_marker: number[][] }[];
    }>("GET", `/api/markers/placements?rig=${enc(rig)}${sizeMm === undefined ? "" : `&size_mm=${sizeMm}`}`),
  chooseSheet: (rig: string, sizeMm: number) =>
    request<SetupState>("POST", "/api/markers/choose", { rig, size_mm: sizeMm }),
  calibrationViews: () => request<CalibrationState>("GET", "/api/calibration/camera/views"),
  clearViews: () => request<CalibrationState>("DELETE", "/api/calibration/camera/views"),
  dropView: (id: number) => request<CalibrationState>("DELETE", `/api/calibration/camera/views/${id}`),
  addView: async (jpeg: Blob): Promise<CalibrationState> => {
    const response = await fetch("/api/calibration/camera/views", { method: "POST", body: jpeg });
    return answer<CalibrationState>(response, "POST view");
  },
  solveCamera: () => request<SolveAnswer>("POST", "/api/calibration/camera/solve"),
  characters: () => request<{ characters: string[]; in_use: string }>("GET", "/api/characters"),
  character: (name: string) => request<CharacterInfo>("GET", `/api/characters/${enc(name)}`),
  uploadCharacter: async (file: File): Promise<CharacterInfo> => {
    const response = await fetch(`/api/characters?filename=${enc(file.name)}`, {
      method: "POST",
      body: file,
    });
    return answer<CharacterInfo>(response, `upload ${file.name}`);
  },
  saveBoneMap: (name: string, map: Record<string, string | null>) =>
    request<CharacterInfo>("PUT", `/api/characters/${enc(name)}/bone_map`, map),
  useCharacter: (name: string) => request<CharacterInfo>("POST", `/api/characters/${enc(name)}/use`),
};
