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
  top_k: number;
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
};
