// JPEG encoding off the page's main thread. Chromium encodes a main-thread canvas's blob in
// idle time (up to a second late when the page is busy); in a worker it starts at once.
const JPEG_QUALITY = 0.8;
let canvas: OffscreenCanvas | null = null;

interface EncodeRequest {
  bitmap: ImageBitmap;
}

self.onmessage = (event: MessageEvent<EncodeRequest>) => {
  const { bitmap } = event.data;
  if (canvas === null || canvas.width !== bitmap.width || canvas.height !== bitmap.height) {
    canvas = new OffscreenCanvas(bitmap.width, bitmap.height);
  }
  const context = canvas.getContext("2d");
  if (context === null) {
    bitmap.close();
    (self as unknown as Worker).postMessage({ blob: null });
    return;
  }
  context.drawImage(bitmap, 0, 0);
  bitmap.close();
  canvas
    .convertToBlob({ type: "image/jpeg", quality: JPEG_QUALITY })
    .then((blob) => (self as unknown as Worker).postMessage({ blob }))
    .catch(() => (self as unknown as Worker).postMessage({ blob: null }));
};
