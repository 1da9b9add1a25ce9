// Capture: key poses (Space or the button; the server averages a short hold of frames) and
// continuous takes (R or the button) with a 3-2-1 countdown and a recording light.
import { nowMs, type LiveLink } from "./live";

export type RecordState = "idle" | "countdown" | "recording" | "saving";

export class Capture {
  private link: LiveLink;
  private els: {
    keyframe: HTMLButtonElement;
    record: HTMLButtonElement;
    recordLabel: HTMLElement;
    done: HTMLButtonElement;
    clear: HTMLButtonElement;
    count: HTMLElement;
    countdown: HTMLElement;
    light: HTMLElement;
    lightTime: HTMLElement;
    name: HTMLInputElement;
    videoWrap: HTMLElement;
  };
  state: RecordState = "idle";
  keyframes = 0;
  private pendingKeyframes = 0;
  private countdownTimer = 0;
  private recordStart = 0;
  private lightTimer = 0;
  onBeforeCapture: () => void = () => undefined;
  onError: (message: string) => void = () => undefined;

  constructor(link: LiveLink, els: Capture["els"]) {
    this.link = link;
    this.els = els;
    els.keyframe.addEventListener("click", () => this.keyframe());
    els.record.addEventListener("click", () => this.toggleRecord());
    els.done.addEventListener("click", () => this.saveKeyframes());
    els.clear.addEventListener("click", () => this.clearKeyframes());
    this.render();
  }

  private takeName(): string | undefined {
    const name = this.els.name.value.trim();
    return name.length > 0 ? name : undefined;
  }

  keyframe(): void {
    if (this.state !== "idle") return;
    this.onBeforeCapture();
    // t: the server averages only frames captured after the key was pressed
    if (!this.link.control({ type: "keyframe", t: nowMs() })) {
      this.onError("not connected to the studio server");
      return;
    }
    this.pendingKeyframes += 1;
    this.els.videoWrap.classList.remove("flash");
    void this.els.videoWrap.offsetWidth; // restart the flash animation
    this.els.videoWrap.classList.add("flash");
    this.render();
  }

  saveKeyframes(): void {
    if (this.keyframes === 0 || this.state !== "idle") return;
    const message: Record<string, unknown> = { type: "keyframes_done" };
    const name = this.takeName();
    if (name) message.name = name;
    if (this.link.control(message)) this.els.name.value = "";
  }

  clearKeyframes(): void {
    // Saving nothing: the server starts a new key-pose take with the next key pose.
    if (this.keyframes === 0) return;
    this.link.control({ type: "keyframes_clear" });
    this.keyframes = 0;
    this.render();
  }

  toggleRecord(): void {
    if (this.state === "idle") this.startCountdown();
    else if (this.state === "countdown") this.cancelCountdown();
    else if (this.state === "recording") this.stopRecord();
  }

  private startCountdown(): void {
    if (!this.link.open) {
      this.onError("not connected to the studio server");
      return;
    }
    this.onBeforeCapture();
    this.state = "countdown";
    let remaining = 3;
    const show = (): void => {
      this.els.countdown.hidden = false;
      this.els.countdown.textContent = String(remaining);
      this.els.countdown.classList.remove("tick");
      void this.els.countdown.offsetWidth;
      this.els.countdown.classList.add("tick");
    };
    show();
    this.countdownTimer = window.setInterval(() => {
      remaining -= 1;
      if (remaining > 0) {
        show();
        return;
      }
      window.clearInterval(this.countdownTimer);
      this.els.countdown.hidden = true;
      this.beginRecording();
    }, 1000);
    this.render();
  }

  private cancelCountdown(): void {
    window.clearInterval(this.countdownTimer);
    this.els.countdown.hidden = true;
    this.state = "idle";
    this.render();
  }

  private beginRecording(): void {
    if (!this.link.control({ type: "record_start", t: nowMs() })) {
      this.state = "idle";
      this.onError("not connected to the studio server");
      this.render();
      return;
    }
    this.state = "recording";
    this.recordStart = performance.now();
    this.els.light.hidden = false;
    this.lightTimer = window.setInterval(() => {
      const seconds = (performance.now() - this.recordStart) / 1000;
      this.els.lightTime.textContent = `REC ${seconds.toFixed(1)} s`;
    }, 100);
    this.render();
  }

  private stopRecord(): void {
    const message: Record<string, unknown> = { type: "record_stop" };
    const name = this.takeName();
    if (name) message.name = name;
    window.clearInterval(this.lightTimer);
    this.els.light.hidden = true;
    this.state = "saving";
    if (this.link.control(message)) this.els.name.value = "";
    else this.state = "idle";
    this.render();
    // If the server never confirms, do not lock the buttons.
    window.setTimeout(() => {
      if (this.state === "saving") {
        this.state = "idle";
        this.render();
      }
    }, 10000);
  }

  /** The server confirmed a key pose. */
  keyframeAdded(count: number): void {
    this.pendingKeyframes = Math.max(0, this.pendingKeyframes - 1);
    this.keyframes = count;
    this.render();
  }

  /** The server saved a take (key poses or continuous). */
  takeSaved(mode: string): void {
    if (mode === "keyframe") {
      this.keyframes = 0;
      this.pendingKeyframes = 0;
    }
    if (this.state === "saving") this.state = "idle";
    this.render();
  }

  /** The server says whether it is recording (each pose answer carries it). */
  serverRecording(recording: boolean): void {
    if (!recording && this.state === "recording" && performance.now() - this.recordStart > 2000) {
      // the server stopped (for example after a reconnect): follow it
      window.clearInterval(this.lightTimer);
      this.els.light.hidden = true;
      this.state = "idle";
      this.render();
    }
  }

  private render(): void {
    const { record, recordLabel, keyframe, done, clear, count } = this.els;
    record.dataset.recording = this.state === "recording" ? "true" : "false";
    record.dataset.state = this.state;
    record.classList.toggle("active", this.state === "recording");
    recordLabel.textContent =
      this.state === "countdown"
        ? "Cancel"
        : this.state === "recording"
          ? "Stop"
          : this.state === "saving"
            ? "Saving…"
            : "Record";
    record.disabled = this.state === "saving";
    keyframe.disabled = this.state !== "idle";
    done.disabled = this.keyframes === 0 || this.state !== "idle";
    clear.disabled = this.keyframes === 0;
    const pending = this.pendingKeyframes > 0 ? " · holding…" : "";
    count.textContent = `${this.keyframes} key pose${this.keyframes === 1 ? "" : "s"}${pending}`;
    count.dataset.count = String(this.keyframes);
  }
}
