// Camera frames to JPEG, off the page's main thread and without the GPU process.
//
// The page hands over the camera track's frames (a ReadableStream of VideoFrames from
// MediaStreamTrackProcessor) and "credits": one credit is one frame the page may send now
// (at most two frames are in flight on the socket). The worker keeps only the newest frame and
// encodes it as soon as it has both a new frame and a credit, so no camera frame waits for a
// message round trip through the page's busy main thread. The JPEG bytes go back to the page
// as a transferred ArrayBuffer. Drawing the <video> element instead goes through the GPU
// process, which in a browser without a GPU also renders the 3D view in software.
const JPEG_QUALITY = 0.8;

type PageMessage =
  | { type: "stream"; stream: ReadableStream<VideoFrame> }
  | { type: "credit" }
  | { type: "reset" };

let latest: VideoFrame | null = null;
let credits = 0;
let busy = false;
let canvas: OffscreenCanvas | null = null;
const post = (message: unknown, transfer: Transferable[] = []): void =>
  (self as unknown as Worker).postMessage(message, transfer);

async function encode(): Promise<void> {
  const frame = latest;
  if (frame === null || credits <= 0 || busy) return;
  latest = null;
  credits -= 1;
  busy = true;
  const started = performance.now();
  try {
    const width = frame.displayWidth;
    const height = frame.displayHeight;
    if (canvas === null || canvas.width !== width || canvas.height !== height) {
      canvas = new OffscreenCanvas(width, height);
    }
    const context = canvas.getContext("2d", { willReadFrequently: true });
    if (context === null) throw new Error("no 2D context in the worker");
    context.drawImage(frame, 0, 0, width, height);
    frame.close();
    const blob = await canvas.convertToBlob({ type: "image/jpeg", quality: JPEG_QUALITY });
    const bytes = await blob.arrayBuffer();
    post({ type: "jpeg", bytes, width, height, encodeMs: performance.now() - started }, [bytes]);
  } catch (error) {
    frame.close();
    post({ type: "failed", message: String(error), consumed: true });
  } finally {
    busy = false;
  }
  // A newer frame may have come while this one was encoded.
  if (latest !== null && credits > 0) void encode();
}

async function read(stream: ReadableStream<VideoFrame>): Promise<void> {
  const reader = stream.getReader();
  for (;;) {
    const { value, done } = await reader.read();
    if (done) break;
    latest?.close();
    latest = value;
    post({ type: "frame" });
    void encode();
  }
  post({ type: "ended" });
}

self.onmessage = (event: MessageEvent<PageMessage>) => {
  const message = event.data;
  if (message.type === "stream") {
    read(message.stream).catch((error: unknown) => post({ type: "failed", message: String(error) }));
  } else if (message.type === "credit") {
    credits += 1;
    void encode();
  } else {
    credits = 0;
  }
};

export {};
