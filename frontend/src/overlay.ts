// Draws each detected marker's outline and id over the video, coloured by its joint's state.
import type { JointState } from "./api";
import type { MarkerSeen } from "./live";

export const STATE_COLOURS: Record<JointState, string> = {
  observed: "#3ddc84",
  inferred: "#f5b83d",
  predicted: "#4da3ff",
  unknown: "#6b7280",
};

export class MarkerOverlay {
  private canvas: HTMLCanvasElement;
  private context: CanvasRenderingContext2D;

  constructor(canvas: HTMLCanvasElement) {
    this.canvas = canvas;
    const context = canvas.getContext("2d");
    if (context === null) throw new Error("no 2D canvas");
    this.context = context;
  }

  /**
   * Draw the markers of one answer.
   *
   * `frameSize` is the size of the frame the server saw (corners are its pixels); the canvas is
   * resized to the displayed video so lines stay sharp.
   */
  draw(
    markers: MarkerSeen[],
    frameSize: [number, number],
    stateOfSegment: (segment: string | null | undefined) => JointState,
  ): void {
    const canvas = this.canvas;
    const rect = canvas.getBoundingClientRect();
    const dpr = window.devicePixelRatio || 1;
    const width = Math.max(1, Math.round(rect.width * dpr));
    const height = Math.max(1, Math.round(rect.height * dpr));
    if (canvas.width !== width || canvas.height !== height) {
      canvas.width = width;
      canvas.height = height;
    }
    const ctx = this.context;
    ctx.clearRect(0, 0, width, height);
    const [frameW, frameH] = frameSize;
    if (frameW <= 0 || frameH <= 0) return;
    // The video is shown with object-fit: contain; map frame pixels into the letterboxed area.
    const scale = Math.min(width / frameW, height / frameH);
    const offX = (width - frameW * scale) / 2;
    const offY = (height - frameH * scale) / 2;
    ctx.lineJoin = "round";
    // smaller ids where the video is shown small (two cameras side by side)
    const fontPx = (scale / dpr >= 0.7 ? 12 : 10) * dpr;
    ctx.font = `600 ${Math.round(fontPx)}px "Inter", system-ui, sans-serif`;
    ctx.textAlign = "center";
    ctx.textBaseline = "middle";
    for (const marker of markers) {
      if (marker.corners.length < 4) continue;
      const points = marker.corners.map(([x, y]) => [offX + x * scale, offY + y * scale]);
      const colour = STATE_COLOURS[stateOfSegment(marker.segment)];
      ctx.beginPath();
      points.forEach(([x, y], i) => (i === 0 ? ctx.moveTo(x, y) : ctx.lineTo(x, y)));
      ctx.closePath();
      ctx.fillStyle = `${colour}33`;
      ctx.fill();
      ctx.lineWidth = 2 * dpr;
      ctx.strokeStyle = colour;
      ctx.stroke();
      // the first corner marks the marker's orientation
      ctx.beginPath();
      ctx.arc(points[0][0], points[0][1], 3 * dpr, 0, Math.PI * 2);
      ctx.fillStyle = colour;
      ctx.fill();
      const cx = points.reduce((s, p) => s + p[0], 0) / points.length;
      const cy = points.reduce((s, p) => s + p[1], 0) / points.length;
      const label = String(marker.id);
      const boxW = ctx.measureText(label).width + 6 * dpr;
      const boxH = fontPx + 3 * dpr;
      ctx.fillStyle = "rgba(10, 12, 16, 0.78)";
      ctx.fillRect(cx - boxW / 2, cy - boxH / 2, boxW, boxH);
      ctx.fillStyle = "#ffffff";
      ctx.fillText(label, cx, cy + 0.5);
    }
  }

  clear(): void {
    this.context.clearRect(0, 0, this.canvas.width, this.canvas.height);
  }
}
