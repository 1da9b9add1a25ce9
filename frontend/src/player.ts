// Plays a motion on the character: looped, with a timeline to scrub and the feet's ground
// contacts drawn under it. Also replays a take (its frames carry the character's bone rotations).
import type { Animation, QuatXYZW, TakeFrame } from "./api";
import type { CharacterView } from "./viewer";

/** One frame: rotations in a bone-name order (animations) or keyed by bone name (takes). */
export type ClipFrame =
  | { kind: "ordered"; names: string[]; rotations: QuatXYZW[] }
  | { kind: "named"; bones: Record<string, QuatXYZW> };

export interface Clip {
  label: string;
  fps: number;
  nFrames: number;
  /** Bone rotations of frame i. */
  frame(i: number): ClipFrame;
  root(i: number): [number, number, number] | null;
  contacts: { left: boolean[]; right: boolean[] } | null;
  ghost: { fps: number; names: string[]; rotations: QuatXYZW[][] } | null;
}

export function clipFromAnimation(label: string, animation: Animation): Clip {
  return {
    label,
    fps: animation.fps,
    nFrames: animation.n_frames,
    frame: (i) => ({ kind: "ordered", names: animation.bones, rotations: animation.rotations[i] }),
    root: (i) => animation.root_positions?.[i] ?? null,
    contacts: animation.contacts
      ? { left: animation.contacts.left_foot, right: animation.contacts.right_foot }
      : null,
    ghost: animation.ghost
      ? { fps: animation.ghost.fps, names: animation.ghost.bones, rotations: animation.ghost.rotations }
      : null,
  };
}

export function clipFromTake(label: string, frames: TakeFrame[], isKeyframes: boolean): Clip {
  const times = frames.map((f) => f.t);
  const duration = times.length > 1 ? times[times.length - 1] - times[0] : 0;
  // Key poses are shown one per second; continuous takes at their own rate.
  const fps = isKeyframes || duration <= 0 ? 1 : (frames.length - 1) / duration;
  return {
    label,
    fps,
    nFrames: frames.length,
    frame: (i) => ({ kind: "named", bones: frames[i].bones }),
    root: () => null,
    contacts: null,
    ghost: null,
  };
}

export class Player {
  private view: CharacterView;
  private timeline: HTMLInputElement;
  private playButton: HTMLButtonElement;
  private label: HTMLElement;
  private contactsCanvas: HTMLCanvasElement;
  private clip: Clip | null = null;
  private position = 0;
  private playing = false;
  private lastTime = 0;
  private ghostVisible = true;
  onFrame: (i: number) => void = () => undefined;

  constructor(
    view: CharacterView,
    timeline: HTMLInputElement,
    playButton: HTMLButtonElement,
    label: HTMLElement,
    contactsCanvas: HTMLCanvasElement,
  ) {
    this.view = view;
    this.timeline = timeline;
    this.playButton = playButton;
    this.label = label;
    this.contactsCanvas = contactsCanvas;
    timeline.addEventListener("input", () => {
      this.position = Number(timeline.value);
      this.show();
    });
    playButton.addEventListener("click", () => this.toggle());
    new ResizeObserver(() => this.drawContacts()).observe(contactsCanvas);
    const tick = (time: number): void => {
      if (this.playing && this.clip !== null) {
        const dt = Math.min(0.25, (time - this.lastTime) / 1000);
        this.position = (this.position + dt * this.clip.fps) % this.clip.nFrames;
        this.show();
      }
      this.lastTime = time;
      requestAnimationFrame(tick);
    };
    requestAnimationFrame(tick);
  }

  get active(): boolean {
    return this.clip !== null;
  }

  get isPlaying(): boolean {
    return this.playing;
  }

  /** Load a clip; keep the relative position when the same motion is reloaded (follow timing). */
  load(clip: Clip, keepPhase = false): void {
    const phase = keepPhase && this.clip ? this.position / Math.max(1, this.clip.nFrames) : 0;
    this.clip = clip;
    this.position = phase * clip.nFrames;
    this.timeline.max = String(Math.max(0, clip.nFrames - 1));
    this.timeline.disabled = clip.nFrames < 2;
    this.playButton.disabled = false;
    this.view.setGhostVisible(this.ghostVisible && clip.ghost !== null);
    this.drawContacts();
    this.play();
  }

  unload(): void {
    this.pause();
    this.clip = null;
    this.timeline.disabled = true;
    this.timeline.value = "0";
    this.playButton.disabled = true;
    this.label.textContent = "–";
    this.view.setGhostVisible(false);
    this.view.setContacts(false, false, false);
    this.drawContacts();
  }

  setGhost(visible: boolean): void {
    this.ghostVisible = visible;
    this.view.setGhostVisible(visible && (this.clip?.ghost ?? null) !== null);
  }

  play(): void {
    if (this.clip === null) return;
    this.playing = true;
    this.playButton.textContent = "❚❚";
    this.playButton.dataset.playing = "true";
  }

  pause(): void {
    this.playing = false;
    this.playButton.textContent = "▶";
    this.playButton.dataset.playing = "false";
  }

  toggle(): void {
    if (this.playing) this.pause();
    else this.play();
  }

  private show(): void {
    const clip = this.clip;
    if (clip === null) return;
    const i = Math.min(clip.nFrames - 1, Math.max(0, Math.floor(this.position)));
    const pose = clip.frame(i);
    if (pose.kind === "ordered") {
      this.view.applyFrame(pose.names, pose.rotations, clip.root(i), "character");
    } else {
      this.view.applyBones(pose.bones, "character");
    }
    if (clip.ghost !== null && clip.ghost.rotations.length > 0) {
      const g = clip.ghost;
      const gi = Math.min(
        g.rotations.length - 1,
        Math.floor((i / Math.max(1, clip.nFrames)) * g.rotations.length),
      );
      this.view.applyFrame(g.names, g.rotations[gi], null, "ghost");
    }
    if (clip.contacts !== null) {
      this.view.setContacts(!!clip.contacts.left[i], !!clip.contacts.right[i], true);
    }
    this.timeline.value = String(i);
    this.label.textContent = `${i + 1} / ${clip.nFrames} · ${(i / clip.fps).toFixed(2)} s`;
    this.drawPlayhead(i);
    this.onFrame(i);
  }

  private drawContacts(): void {
    this.drawPlayhead(this.clip ? Math.floor(this.position) : -1);
  }

  private drawPlayhead(i: number): void {
    const canvas = this.contactsCanvas;
    const rect = canvas.getBoundingClientRect();
    const width = Math.max(1, Math.round(rect.width));
    if (canvas.width !== width) canvas.width = width;
    const height = canvas.height;
    const ctx = canvas.getContext("2d");
    if (ctx === null) return;
    ctx.clearRect(0, 0, width, height);
    const clip = this.clip;
    if (clip === null || clip.nFrames === 0) return;
    const rowH = (height - 4) / 2;
    ctx.font = "9px system-ui, sans-serif";
    if (clip.contacts !== null) {
      const rows: [string, boolean[]][] = [
        ["L", clip.contacts.left],
        ["R", clip.contacts.right],
      ];
      rows.forEach(([, flags], r) => {
        const y = 1 + r * (rowH + 2);
        ctx.fillStyle = "#232833";
        ctx.fillRect(0, y, width, rowH);
        ctx.fillStyle = r === 0 ? "#ffb347" : "#ff8c5a";
        const n = flags.length;
        let start = -1;
        for (let k = 0; k <= n; k++) {
          const on = k < n && flags[k];
          if (on && start < 0) start = k;
          if (!on && start >= 0) {
            ctx.fillRect((start / n) * width, y, ((k - start) / n) * width, rowH);
            start = -1;
          }
        }
      });
    }
    if (i >= 0) {
      ctx.fillStyle = "#ffffff";
      ctx.fillRect((i / Math.max(1, clip.nFrames - 1)) * (width - 2), 0, 2, height);
    }
  }
}
