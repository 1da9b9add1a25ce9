// The live link: camera frames go to the server as binary JPEG over WS /ws/live, poses come back
// as one JSON message per frame (docs/studio.md). At most two frames are in flight; the newest
// camera frame is the one sent, so nothing queues.
import type { JointPose, QuatXYZW } from "./api";

export interface MarkerSeen {
  id: number;
  segment?: string | null;
  corners: [number, number][];
  /** Marker centre in the camera frame, metres (from the calibration, or the default camera). */
  position_m?: [number, number, number];
}

export interface PoseMessage {
  type: "pose";
  frame: number;
  client_frame?: number | null;
  t: number;
  size: [number, number];
  markers: MarkerSeen[];
  joints: JointPose[];
  bones: Record<string, QuatXYZW>;
  recording: boolean;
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

type WorkerAnswer =
  | { type: "frame" }
  | { type: "ended" }
  | { type: "jpeg"; bytes: ArrayBuffer; width: number; height: number; encodeMs: number }
  | { type: "failed"; message: string; consumed?: boolean };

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
  private video: HTMLVideoElement;
  private canvas: HTMLCanvasElement | null = null;
  private nextId = 1;
  private sentAt = new Map<number, number>();
  private encoding = false;
  private freshVideoFrame = false;
  private closed = false;
  readonly stats = new LinkStats();
  onPose: (pose: PoseMessage, rttMs: number | null) => void = () => undefined;
  onMessage: (message: ServerMessage) => void = () => undefined;
  onState: (open: boolean) => void = () => undefined;

  constructor(video: HTMLVideoElement) {
    this.video = video;
    this.watchVideo();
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
      this.sentAt.clear();
      this.resetWorker();
      this.onState(true);
      this.pump();
    };
    socket.onclose = () => {
      this.onState(false);
      this.sentAt.clear();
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

  private receive(message: ServerMessage): void {
    const now = performance.now();
    // A pose or an error answers a frame; "dropped" says the server skipped one (latest wins).
    const isAnswer =
      message.type === "pose" ||
      message.type === "dropped" ||
      (message.type === "error" && "client_frame" in message);
    let rtt: number | null = null;
    if (isAnswer) {
      const id = typeof message.client_frame === "number" ? message.client_frame : null;
      rtt = this.settle(id, now);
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

  /** Retire the answered frame (and older ones the server dropped); return its round trip. */
  private settle(id: number | null, now: number): number | null {
    if (this.sentAt.size === 0) return null;
    const key = id !== null && this.sentAt.has(id) ? id : Math.min(...this.sentAt.keys());
    const sent = this.sentAt.get(key);
    for (const k of [...this.sentAt.keys()]) {
      if (k <= key) {
        if (k < key) this.stats.lost += 1;
        this.sentAt.delete(k);
      }
    }
    return sent === undefined ? null : now - sent;
  }

  private watchVideo(): void {
    const video = this.video;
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
    const video = this.video;
    if (!this.trackFrames && (video.readyState < 2 || video.videoWidth === 0)) return;
    this.freshVideoFrame = false;
    this.encoding = true;
    const started = performance.now();
    // The bytes are read before sending: a Blob would be read by the socket later, unseen.
    this.encodeHere(video)
      .then(async (blob) => (blob === null ? null : blob.arrayBuffer()))
      .then((bytes) => {
        this.encoding = false;
        this.noteEncode(performance.now() - started);
        if (bytes !== null) this.send(bytes);
        this.pump();
      })
      .catch((error: unknown) => {
        this.encoding = false;
        console.error("frame encoding failed", error);
      });
  }

  private send(bytes: ArrayBuffer): void {
    if (!this.open || this.socket === null) return;
    const id = this.nextId++;
    this.socket.send(JSON.stringify({ type: "frame_id", id }));
    this.socket.send(bytes);
    this.sentAt.set(id, performance.now());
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
   * Take frames straight from the camera's track when the browser can (Chromium's
   * MediaStreamTrackProcessor): decoded and encoded in a worker on the CPU. Otherwise the
   * <video> element is drawn on each new frame.
   */
  setTrack(track: MediaStreamTrack | null): void {
    this.frameWorker?.terminate();
    this.frameWorker = null;
    this.trackFrames = false;
    this.granted = 0;
    const Processor = (window as unknown as { MediaStreamTrackProcessor?: TrackProcessorClass })
      .MediaStreamTrackProcessor;
    if (track === null || Processor === undefined || this.pageEncoder) return;
    try {
      const processor = new Processor({ track: track.clone() });
      const worker = new Worker(new URL("./frames.worker.ts", import.meta.url), {
        type: "module",
      });
      worker.onmessage = (event: MessageEvent<WorkerAnswer>) => this.fromWorker(event.data);
      worker.postMessage({ type: "stream", stream: processor.readable }, [processor.readable]);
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
      this.stats.videoFrames += 1;
    } else if (message.type === "jpeg") {
      this.granted = Math.max(0, this.granted - 1);
      this.noteEncode(message.encodeMs);
      this.send(message.bytes);
      this.pump();
    } else if (message.type === "failed") {
      console.warn("frame worker:", message.message);
      if (message.consumed === true) {
        this.granted = Math.max(0, this.granted - 1);
        this.pump();
      }
    }
  }

  private async encodeHere(video: HTMLVideoElement): Promise<Blob | null> {
    const width = video.videoWidth;
    const height = video.videoHeight;
    if (this.canvas === null || this.canvas.width !== width || this.canvas.height !== height) {
      this.canvas = Object.assign(document.createElement("canvas"), { width, height });
    }
    const canvas = this.canvas;
    const context = canvas.getContext("2d");
    if (context === null) return null;
    context.drawImage(video, 0, 0, width, height);
    return new Promise((resolve) => canvas.toBlob(resolve, "image/jpeg", JPEG_QUALITY));
  }
}
