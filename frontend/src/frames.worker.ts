// Camera frames to JPEG, off the page's main thread and without the GPU process.
//
// The page hands over each camera's track frames (a ReadableStream of VideoFrames from
// MediaStreamTrackProcessor, one per camera: one or two) and "credits": one credit is one send
// the page may make now (at most two in flight per camera). The worker keeps only the newest
// frame of each camera and, as soon as it holds a credit and a new frame of every camera,
// encodes them together (a pair with two cameras) and hands the JPEG bytes to the page as
// transferred ArrayBuffers, each with its camera and capture time (ms since the epoch, when
// the frame was read from the track: the page's and the worker's clocks agree on it). So no
// camera frame waits for a message round trip through the page's busy main thread. Drawing
// the <video> element instead goes through the GPU process, which in a browser without a
// GPU also renders the 3D view in software.
const JPEG_QUALITY = 0.8;

type PageMessage =
  | { type: "cameras"; count: number }
  | { type: "stream"; camera: number; stream: ReadableStream<VideoFrame> }
  | { type: "credit" }
  | { type: "reset" };

interface Held {
  frame: VideoFrame;
  t: number;
}

let count = 1;
const latest: (Held | null)[] = [null, null];
const canvases: (OffscreenCanvas | null)[] = [null, null];
let credits = 0;
let busy = false;
const post = (message: unknown, transfer: Transferable[] = []): void =>
  (self as unknown as Worker).postMessage(message, transfer);

async function toJpeg(held: Held, camera: number): Promise<{ camera: number; bytes: ArrayBuffer; t: number }> {
  const frame = held.frame;
  try {
    const width = frame.displayWidth;
    const height = frame.displayHeight;
    let canvas = canvases[camera] ?? null;
    if (canvas === null || canvas.width !== width || canvas.height !== height) {
      canvas = new OffscreenCanvas(width, height);
      canvases[camera] = canvas;
    }
    const context = canvas.getContext("2d", { willReadFrequently: true });
    if (context === null) throw new Error("no 2D context in the worker");
    context.drawImage(frame, 0, 0, width, height);
    const blob = await canvas.convertToBlob({ type: "image/jpeg", quality: JPEG_QUALITY });
    return { camera, bytes: await blob.arrayBuffer(), t: held.t };
  } finally {
    frame.close();
  }
}

async function encode(): Promise<void> {
  if (credits <= 0 || busy) return;
  const held = latest.slice(0, count);
  if (held.some((h) => h === null || h === undefined)) return;
  for (let c = 0; c < count; c += 1) latest[c] = null;
  credits -= 1;
  busy = true;
  const started = performance.now();
  try {
    const frames = await Promise.all((held as Held[]).map((h, camera) => toJpeg(h, camera)));
    post(
      { type: "jpegs", frames, encodeMs: performance.now() - started },
      frames.map((f) => f.bytes),
    );
  } catch (error) {
    post({ type: "failed", message: String(error), consumed: true });
  } finally {
    busy = false;
  }
  // Newer frames may have come while these were encoded.
  if (credits > 0) void encode();
}

async function read(camera: number, stream: ReadableStream<VideoFrame>): Promise<void> {
  const reader = stream.getReader();
  for (;;) {
    const { value, done } = await reader.read();
    if (done) break;
    latest[camera]?.frame.close();
    latest[camera] = { frame: value, t: performance.timeOrigin + performance.now() };
    post({ type: "frame", camera });
    void encode();
  }
  post({ type: "ended", camera });
}

self.onmessage = (event: MessageEvent<PageMessage>) => {
  const message = event.data;
  if (message.type === "cameras") {
    count = Math.max(1, Math.min(2, message.count));
  } else if (message.type === "stream") {
    read(message.camera, message.stream).catch((error: unknown) =>
      post({ type: "failed", message: String(error) }),
    );
  } else if (message.type === "credit") {
    credits += 1;
    void encode();
  } else {
    credits = 0;
  }
};

export {};
