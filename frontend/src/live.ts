// The live link: camera frames go to the server as binary JPEG over WS /ws/live, poses come back
// as one JSON message per frame (docs/studio.md). At most two frames are in flight per camera;
// the newest camera frame is the one sent, so nothing queues. With two cameras each send is a
// pair, one frame of each camera, tagged with its camera and capture time; the server pairs
// them by that time and answers the pair with one pose.
import type { JointPose, PuppetProgress, QuatXYZW } from "./api";

export interface MarkerSeen {
  id: number;
  segment?: string | null;
  corners: [number, number][];
  /** Marker centre in the camera frame, metres (from the calibration, or the default camera). */
  position_m?: [number, number, number];
}

/** One camera's markers in a two-camera pose (corners in that camera's pixels). */
export interface CameraView {
  camera: number;
  size: [number, number];
  markers: MarkerSeen[];
}

export interface PoseMessage {
  type: "pose";
  frame: number;
  client_frame?: number | null;
  /** Two cameras: the ids of the pair's frames (camera 0's first). */
  client_frames?: number[];
  cameras?: number;
  views?: CameraView[];
  t: number;
  size: [number, number];
  markers: MarkerSeen[];
  joints: JointPose[];
  bones: Record<string, QuatXYZW>;
  recording: boolean;
  /** While a puppet calibration records: how far it has come. */
  puppet?: PuppetProgress;
  /** True when a calibrated camera gives the markers' positions in metres. */
  metric?: boolean;
  timings_ms: Record<string, number>;
  dropped: number;
}

export interface ServerMessage {
  type: string;
  [key: string]: unknown;
}

interface TrackProcessorClass {
  new (init: { track: MediaStreamTrack }): { readable: ReadableStream };
}

export interface EncodedFrame {
  camera: number;
  bytes: ArrayBuffer;
  /** Capture time, ms since the epoch (performance.timeOrigin + performance.now()). */
  t: number;
}

type WorkerAnswer =
  | { type: "frame"; camera: number }
  | { type: "ended"; camera: number }
  | { type: "jpegs"; frames: EncodedFrame[]; encodeMs: number }
  | { type: "failed"; message: string; consumed?: boolean };

/**
 * Milliseconds since the epoch, the same clock in the page and its workers: the frames'
 * capture time `t`, and the `t` of a recording's start (`record_start`, `puppet_start`) and of
 * a key pose (`keyframe`), so the server leaves out the frames captured before Start (or the
 * key) that were still on their way.
 */
export const nowMs = (): number => performance.timeOrigin + performance.now();

const MAX_IN_FLIGHT = 2;
const STALE_MS = 3000;
const JPEG_QUALITY = 0.8;

/** Rolling statistics of the answers: frames per second and round-trip latency. */
export class LinkStats {
  private answerTimes: number[] = [];
  private rtts: number[] = [];
  /** Every round trip measured so far (ms), for the benchmark; bounded. */
  readonly history: number[] = [];
  answered = 0;
  lost = 0;
  sent = 0;
  videoFrames = 0;
  /** Milliseconds spent grabbing and JPEG-encoding each frame sent (last 200). */
  readonly encodeMs: number[] = [];

  addAnswer(now: number, rttMs: number | null): void {
    this.answered += 1;
    this.answerTimes.push(now);
    while (this.answerTimes.length > 0 && now - this.answerTimes[0] > 2000) this.answerTimes.shift();
    if (rttMs !== null) {
      this.rtts.push(rttMs);
      if (this.rtts.length > 60) this.rtts.shift();
      this.history.push(rttMs);
      if (this.history.length > 100000) this.history.splice(0, this.history.length - 100000);
    }
  }

  fps(now: number): number {
    const times = this.answerTimes.filter((t) => now - t <= 2000);
    if (times.length < 2) return 0;
    const span = (times[times.length - 1] - times[0]) / 1000;
    return span > 0 ? (times.length - 1) / span : 0;
  }

  medianRtt(): number | null {
    if (this.rtts.length === 0) return null;
    const sorted = [...this.rtts].sort((a, b) => a - b);
    return sorted[Math.floor(sorted.length / 2)];
  }
}

export class LiveLink {
  private socket: WebSocket | null = null;
  private videos: HTMLVideoElement[];
  private canvases: (HTMLCanvasElement | null)[] = [null, null];
  private nextId = 1;
  /** In-flight sends (a frame, or a pair of frames) by send number: when sent. */
  private sentAt = new Map<number, number>();
  /** The send number of each frame id. */
  private sendOf = new Map<number, number>();
  private nextSend = 1;
  /** Cameras whose frames are sent (1 or 2). */
  private cameraCount = 1;
  private encoding = false;
  private freshVideoFrame = false;
  private closed = false;
  readonly stats = new LinkStats();
  onPose: (pose: PoseMessage, rttMs: number | null) => void = () => undefined;
  onMessage: (message: ServerMessage) => void = () => undefined;
  onState: (open: boolean) => void = () => undefined;

  constructor(videos: HTMLVideoElement[]) {
    this.videos = videos;
    this.watchVideo();
  }

  /** Cameras in use (1 or 2). */
  get cameras(): number {
    return this.cameraCount;
  }

  get inFlight(): number {
    return this.sentAt.size;
  }

  get open(): boolean {
    return this.socket !== null && this.socket.readyState === WebSocket.OPEN;
  }

  connect(): void {
    const url = `${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws/live`;
    const socket = new WebSocket(url);
    socket.binaryType = "arraybuffer";
    this.socket = socket;
    socket.onopen = () => {
      this.forget();
      this.resetWorker();
      if (this.cameraCount > 1) this.control({ type: "cameras", count: this.cameraCount });
      this.onState(true);
      this.pump();
    };
    socket.onclose = () => {
      this.onState(false);
      this.forget();
      this.resetWorker();
      if (!this.closed) window.setTimeout(() => this.connect(), 1000);
    };
    socket.onmessage = (event: MessageEvent) => {
      if (typeof event.data !== "string") return;
      let message: ServerMessage;
      try {
        message = JSON.parse(event.data) as ServerMessage;
      } catch {
        return;
      }
      this.receive(message);
    };
  }

  /** Send a JSON control message ({"type": "keyframe"}, record_start, ...). */
  control(message: Record<string, unknown>): boolean {
    if (!this.open || this.socket === null) return false;
    this.socket.send(JSON.stringify(message));
    return true;
  }

  close(): void {
    this.closed = true;
    this.socket?.close();
  }

  /** Close the socket and open a new one (a new server session: a new rig or camera). */
  reconnect(): void {
    this.socket?.close();
  }

  private forget(): void {
    this.sentAt.clear();
    this.sendOf.clear();
  }

  private receive(message: ServerMessage): void {
    const now = performance.now();
    // A pose or an error answers a frame; "dropped" says the server skipped one (latest wins).
    const isAnswer =
      message.type === "pose" ||
      message.type === "dropped" ||
      (message.type === "error" && "client_frame" in message);
    let rtt: number | null = null;
    if (isAnswer) {
      const ids = Array.isArray(message.client_frames)
        ? (message.client_frames as unknown[])
        : [message.client_frame];
      rtt = this.settle(
        ids.filter((id): id is number => typeof id === "number"),
        now,
      );
    }
    if (message.type === "pose") {
      this.stats.addAnswer(now, rtt);
      this.onPose(message as unknown as PoseMessage, rtt);
    } else if (message.type === "dropped") {
      this.stats.lost += 1;
    } else {
      this.onMessage(message);
    }
    if (isAnswer) this.pump();
  }

  /** Retire the answered send (and older ones the server dropped); return its round trip. */
  private settle(ids: number[], now: number): number | null {
    if (this.sentAt.size === 0) return null;
    const sends = ids.map((id) => this.sendOf.get(id)).filter((k): k is number => k !== undefined);
    const key = sends.length > 0 ? Math.max(...sends) : Math.min(...this.sentAt.keys());
    const sent = this.sentAt.get(key);
    for (const k of [...this.sentAt.keys()]) {
      if (k <= key) {
        if (k < key) this.stats.lost += 1;
        this.sentAt.delete(k);
      }
    }
    for (const [id, k] of [...this.sendOf]) if (k <= key) this.sendOf.delete(id);
    return sent === undefined ? null : now - sent;
  }

  private watchVideo(): void {
    const video = this.videos[0];
    if ("requestVideoFrameCallback" in video) {
      const onFrame = (): void => {
        if (!this.trackFrames) {
          this.freshVideoFrame = true;
          this.stats.videoFrames += 1;
          this.pump();
        }
        video.requestVideoFrameCallback(onFrame);
      };
      video.requestVideoFrameCallback(onFrame);
    } else {
      window.setInterval(() => {
        this.freshVideoFrame = true;
        this.pump();
      }, 1000 / 30);
    }
  }

  private pump(): void {
    const now = performance.now();
    for (const [k, t] of this.sentAt) {
      if (now - t > STALE_MS) {
        this.sentAt.delete(k);
        this.stats.lost += 1;
      }
    }
    if (this.trackFrames && this.frameWorker !== null) {
      // The worker encodes each new camera frame as soon as it holds a credit.
      while (this.open && this.granted + this.sentAt.size < MAX_IN_FLIGHT) {
        this.granted += 1;
        this.frameWorker.postMessage({ type: "credit" });
      }
      return;
    }
    if (!this.open || this.encoding || !this.freshVideoFrame) return;
    if (this.sentAt.size >= MAX_IN_FLIGHT) return;
    const videos = this.videos.slice(0, this.cameraCount);
    if (videos.some((video) => video.readyState < 2 || video.videoWidth === 0)) return;
    this.freshVideoFrame = false;
    this.encoding = true;
    const started = performance.now();
    const t = nowMs();
    // The bytes are read before sending: a Blob would be read by the socket later, unseen.
    Promise.all(
      videos.map(async (video, camera) => {
        const blob = await this.encodeHere(video, camera);
        return blob === null ? null : { camera, bytes: await blob.arrayBuffer(), t };
      }),
    )
      .then((frames) => {
        this.encoding = false;
        this.noteEncode(performance.now() - started);
        const complete = frames.filter((f): f is EncodedFrame => f !== null);
        if (complete.length === frames.length) this.send(complete);
        this.pump();
      })
      .catch((error: unknown) => {
        this.encoding = false;
        console.error("frame encoding failed", error);
      });
  }

  /** Send one frame per camera in use (one "send": it counts once against the in-flight limit). */
  private send(frames: EncodedFrame[]): void {
    if (!this.open || this.socket === null) return;
    if (frames.length !== this.cameraCount) return; // encoded before the camera count changed
    const send = this.nextSend++;
    for (const frame of frames) {
      const id = this.nextId++;
      this.socket.send(
        JSON.stringify({ type: "frame_id", id, camera: frame.camera, t: Math.round(frame.t * 10) / 10 }),
      );
      this.socket.send(frame.bytes);
      this.sendOf.set(id, send);
    }
    this.sentAt.set(send, performance.now());
    this.stats.sent += 1;
  }

  private noteEncode(ms: number): void {
    this.stats.encodeMs.push(ms);
    if (this.stats.encodeMs.length > 200) this.stats.encodeMs.shift();
  }

  /**
   * Frames come from the camera track in a worker where the browser has
   * MediaStreamTrackProcessor (Chromium); `?frames=page` (or another browser) draws the
   * <video> element on each new frame instead.
   */
  private readonly pageEncoder = new URLSearchParams(location.search).get("frames") === "page";

  // ---- frames from the camera track (MediaStreamTrackProcessor, in a worker) ----
  private frameWorker: Worker | null = null;
  private trackFrames = false;
  /** Credits handed to the worker and not yet come back as a JPEG. */
  private granted = 0;

  /**
   * Use these cameras' tracks (camera 0's first; one or two). Frames come straight from the
   * tracks when the browser can (Chromium's MediaStreamTrackProcessor): decoded and encoded
   * in a worker on the CPU. Otherwise the <video> elements are drawn on each new frame.
   * A change of the camera count is sent to the server ({"type": "cameras"}).
   */
  setTracks(tracks: MediaStreamTrack[]): void {
    this.frameWorker?.terminate();
    this.frameWorker = null;
    this.trackFrames = false;
    this.granted = 0;
    const count = Math.max(1, Math.min(2, tracks.length));
    if (count !== this.cameraCount) {
      this.cameraCount = count;
      this.forget();
      this.control({ type: "cameras", count });
    }
    const Processor = (window as unknown as { MediaStreamTrackProcessor?: TrackProcessorClass })
      .MediaStreamTrackProcessor;
    if (tracks.length === 0 || Processor === undefined || this.pageEncoder) return;
    try {
      const worker = new Worker(new URL("./frames.worker.ts", import.meta.url), {
        type: "module",
      });
      worker.onmessage = (event: MessageEvent<WorkerAnswer>) => this.fromWorker(event.data);
      worker.postMessage({ type: "cameras", count: tracks.length });
      tracks.forEach((track, camera) => {
        const processor = new Processor({ track: track.clone() });
        worker.postMessage({ type: "stream", camera, stream: processor.readable }, [
          processor.readable,
        ]);
      });
      this.frameWorker = worker;
      this.trackFrames = true;
      this.pump();
    } catch (error) {
      console.warn("camera frames from the track unavailable, drawing the video", error);
    }
  }

  private resetWorker(): void {
    this.granted = 0;
    this.frameWorker?.postMessage({ type: "reset" });
  }

  private fromWorker(message: WorkerAnswer): void {
    if (message.type === "frame") {
      if (message.camera === 0) this.stats.videoFrames += 1;
    } else if (message.type === "jpegs") {
      this.granted = Math.max(0, this.granted - 1);
      this.noteEncode(message.encodeMs);
      this.send(message.frames);
      this.pump();
    } else if (message.type === "failed") {
      console.warn("frame worker:", message.message);
      if (message.consumed === true) {
        this.granted = Math.max(0, this.granted - 1);
        this.pump();
      }
    }
  }

  private async encodeHere(video: HTMLVideoElement, camera: number): Promise<Blob | null> {
    const width = video.videoWidth;
    const height = video.videoHeight;
    let canvas = this.canvases[camera];
    if (canvas === null || canvas.width !== width || canvas.height !== height) {
      canvas = Object.assign(document.createElement("canvas"), { width, height });
      this.canvases[camera] = canvas;
    }
    const context = canvas.getContext("2d");
    if (context === null) return null;
    context.drawImage(video, 0, 0, width, height);
    return new Promise((resolve) => canvas.toBlob(resolve, "image/jpeg", JPEG_QUALITY));
  }
}
