// Camera frames to JPEG, off the page's main thread and without the GPU process.
//
// The page hands over the camera track's frames (a ReadableStream of VideoFrames from
// MediaStreamTrackProcessor). This worker keeps only the newest frame; when the page asks
// ("want"), it draws that frame on a CPU-backed canvas and encodes it. Drawing the <video>
// element instead goes through the GPU process, which in a browser without a GPU also
// renders the 3D view in software and can hold a frame back by a second.
const JPEG_QUALITY = 0.8;

let latest: VideoFrame | null = null;
let fresh = false;
let wanted = false;
let busy = false;
let canvas: OffscreenCanvas | null = null;
const post = (message: unknown): void => (self as unknown as Worker).postMessage(message);

async function encode(): Promise<void> {
  const frame = latest;
  if (frame === null) return;
  latest = null;
  fresh = false;
  wanted = false;
  busy = true;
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
    post({ type: "jpeg", blob, width, height });
  } catch (error) {
    frame.close();
    post({ type: "failed", message: String(error) });
  } finally {
    busy = false;
  }
}

async function read(stream: ReadableStream<VideoFrame>): Promise<void> {
  const reader = stream.getReader();
  for (;;) {
    const { value, done } = await reader.read();
    if (done) break;
    latest?.close();
    latest = value;
    fresh = true;
    post({ type: "frame" });
    if (wanted && !busy) await encode();
  }
  post({ type: "ended" });
}

self.onmessage = (event: MessageEvent<{ type: string; stream?: ReadableStream<VideoFrame> }>) => {
  const message = event.data;
  if (message.type === "stream" && message.stream) {
    read(message.stream).catch((error: unknown) => post({ type: "failed", message: String(error) }));
  } else if (message.type === "want") {
    wanted = true;
    if (fresh && !busy) void encode();
  }
};

export {};
