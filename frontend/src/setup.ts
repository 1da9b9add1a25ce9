// The set-up dialog (first-run flow): marker sheet, camera calibration, puppet calibration and
// the user's own character. The server keeps which steps are done (GET/POST /api/setup); each
// step's result (the sheet downloaded, camera.yaml, rig.yaml, a character) marks it done.
import {
  api,
  type CalibrationState,
  type CharacterInfo,
  type PuppetAnswer,
  type PuppetProgress,
  type SetupState,
  type SolveAnswer,
  type StepName,
} from "./api";
import { nowMs, type LiveLink } from "./live";
import { CharacterView } from "./viewer";

function byId<T extends HTMLElement>(id: string): T {
  const node = document.getElementById(id);
  if (node === null) throw new Error(`page element #${id} missing`);
  return node as T;
}

const STEP_LABEL: Record<string, string> = { todo: "to do", done: "done", skipped: "skipped" };
const STATUS_COLOUR: Record<string, string> = { ok: "#3ddc84", doubtful: "#f5b83d", user: "#4da3ff" };

export interface SetupHooks {
  link: LiveLink;
  stream: () => MediaStream | null;
  toast: (message: string, kind?: "info" | "error") => void;
  /** A new character is in use: reload the 3D view. */
  characterChanged: (name: string) => void;
  /** The rig or the camera changed: refresh the status (and reconnect for a new rig). */
  statusChanged: (reconnect: boolean) => void;
}

/** JPEG of a video's current frame at its own resolution. */
async function grabJpeg(video: HTMLVideoElement, quality = 0.92): Promise<Blob> {
  const canvas = document.createElement("canvas");
  canvas.width = video.videoWidth;
  canvas.height = video.videoHeight;
  const ctx = canvas.getContext("2d");
  if (ctx === null || canvas.width === 0) throw new Error("the camera shows no picture yet");
  ctx.drawImage(video, 0, 0);
  return new Promise((resolve, reject) =>
    canvas.toBlob(
      (blob) => (blob ? resolve(blob) : reject(new Error("could not encode the frame"))),
      "image/jpeg",
      quality,
    ),
  );
}

/** Size an overlay canvas to its video's picture and return its 2D context (or null). */
function fitOverlay(canvas: HTMLCanvasElement, width: number, height: number): CanvasRenderingContext2D | null {
  canvas.width = width;
  canvas.height = height;
  return canvas.getContext("2d");
}

export class SetupWizard {
  private root = byId<HTMLElement>("setup");
  private pages = [...document.querySelectorAll<HTMLElement>(".setup-page")];
  private navButtons = [...document.querySelectorAll<HTMLButtonElement>(".setup-step")];
  private state: SetupState | null = null;
  private current: StepName = "markers";
  private puppetView: CharacterView | null = null;
  private calibration: CalibrationState | null = null;
  private character: CharacterInfo | null = null;
  private puppetRecording = false;
  private puppetRestarts = 0;
  /** Read by the tests: the last answers of each step. */
  readonly probe: {
    solve: SolveAnswer | null;
    calibration: () => CalibrationState | null;
    puppet: PuppetAnswer | null;
    /** The recording's progress (last pose message) and the solve's fraction done. */
    puppetProgress: PuppetProgress | null;
    puppetSolving: number | null;
    character: () => CharacterInfo | null;
    uploads: number;
  };

  constructor(private hooks: SetupHooks) {
    this.probe = {
      solve: null,
      calibration: () => this.calibration,
      puppet: null,
      puppetProgress: null,
      puppetSolving: null,
      character: () => this.character,
      uploads: 0,
    };
    byId("setup-open").addEventListener("click", () => this.open());
    byId("setup-close").addEventListener("click", () => this.close());
    byId("setup-skip").addEventListener("click", () => void this.skip());
    byId("setup-next").addEventListener("click", () => this.show(this.following(this.current)));
    for (const button of this.navButtons) {
      button.addEventListener("click", () => this.show(button.dataset.step as StepName));
    }
    this.wireMarkers();
    this.wireCamera();
    this.wirePuppet();
    this.wireCharacter();
    document.addEventListener("keydown", (event) => {
      if (this.root.hidden) return;
      event.stopPropagation();
      if (event.key === "Escape") this.close();
      if ((event.key === "c" || event.key === "C") && this.current === "camera") void this.capture();
    }, true);
  }

  get isOpen(): boolean {
    return !this.root.hidden;
  }

  /** Show the set-up state (steps done, skipped, to do); open the dialog on a first run. */
  init(state: SetupState): void {
    this.render(state);
    if (!state.complete && sessionStorage.getItem("puppetcap-setup-closed") === null) {
      this.open(state.next ?? "markers");
    }
  }

  open(step?: StepName): void {
    this.root.hidden = false;
    this.show(step ?? this.state?.next ?? "markers");
  }

  close(): void {
    this.root.hidden = true;
    sessionStorage.setItem("puppetcap-setup-closed", "1");
    this.stopVideos();
  }

  private following(step: StepName): StepName {
    const order: StepName[] = ["markers", "camera", "puppet", "character"];
    return order[(order.indexOf(step) + 1) % order.length];
  }

  private render(state: SetupState): void {
    this.state = state;
    for (const button of this.navButtons) {
      const step = state.steps.find((s) => s.name === button.dataset.step);
      const label = button.querySelector(".step-state");
      if (step && label) {
        button.dataset.state = step.state;
        label.textContent = STEP_LABEL[step.state];
      }
    }
  }

  private async skip(): Promise<void> {
    try {
      this.render(await api.setStep(this.current, "skipped"));
    } catch (error) {
      this.hooks.toast(String(error), "error");
    }
    this.show(this.following(this.current));
  }

  private show(step: StepName): void {
    this.current = step;
    for (const page of this.pages) page.hidden = page.dataset.page !== step;
    for (const button of this.navButtons) button.classList.toggle("active", button.dataset.step === step);
    this.stopVideos();
    if (step === "markers") void this.refreshMarkers(true);
    if (step === "camera") void this.refreshViews();
    if (step === "puppet") this.attach("puppet-video");
    if (step === "character") void this.refreshCharacters();
  }

  private attach(videoId: string): void {
    const video = byId<HTMLVideoElement>(videoId);
    const stream = this.hooks.stream();
    if (stream === null) {
      // the camera is still starting: try again while this step is shown
      const step = this.current;
      window.setTimeout(() => {
        if (!this.root.hidden && this.current === step) this.attach(videoId);
      }, 500);
      return;
    }
    if (video.srcObject !== stream) {
      video.srcObject = stream;
      void video.play().catch(() => undefined);
    }
  }

  private stopVideos(): void {
    for (const id of ["setup-video", "puppet-video"]) {
      const video = byId<HTMLVideoElement>(id);
      if (this.current === "camera" && id === "setup-video" && !this.root.hidden) continue;
      if (this.current === "puppet" && id === "puppet-video" && !this.root.hidden) continue;
      video.srcObject = null;
    }
  }

  // ---- 1: marker sheet ----
  private wireMarkers(): void {
    const rig = byId<HTMLSelectElement>("marker-rig");
    const size = byId<HTMLInputElement>("marker-size");
    const paper = byId<HTMLSelectElement>("marker-paper");
    let timer = 0;
    const changed = (): void => {
      window.clearTimeout(timer);
      timer = window.setTimeout(() => void this.refreshMarkers(false), 300);
    };
    rig.addEventListener("change", () => {
      size.value = "";
      changed();
    });
    size.addEventListener("input", changed);
    paper.addEventListener("change", changed);
    byId<HTMLAnchorElement>("download-markers").addEventListener("click", () => {
      const sizeMm = Number(size.value);
      api
        .chooseSheet(rig.value, sizeMm)
        .then((state) => {
          this.render(state);
          this.hooks.statusChanged(true);
          this.hooks.toast(`Marker sheet for ${rig.value} (${sizeMm} mm): print it at 100 %`);
        })
        .catch((error: unknown) => this.hooks.toast(String(error), "error"));
    });
  }

  private async refreshMarkers(first: boolean): Promise<void> {
    const rig = byId<HTMLSelectElement>("marker-rig");
    const size = byId<HTMLInputElement>("marker-size");
    const paper = byId<HTMLSelectElement>("marker-paper");
    try {
      if (first && rig.options.length === 0) {
        const choices = await api.rigs();
        rig.replaceChildren(
          ...choices.rigs.map((name) => {
            const option = document.createElement("option");
            option.value = option.textContent = name;
            option.selected = name === choices.in_use;
            return option;
          }),
        );
        if (!choices.rigs.includes(choices.in_use)) rig.value = choices.rigs[0] ?? "";
        size.value = String(choices.marker_size_mm);
        size.min = String(choices.size_range_mm[0]);
        size.max = String(choices.size_range_mm[1]);
      }
      if (size.value === "") {
        // a new rig: its own marker size
        const layout = await api.placements(rig.value);
        size.value = String(Math.max(...layout.markers.map((m) => m.size_mm)));
      }
      const sizeMm = Number(size.value);
      const query = api.sheetQuery(rig.value, sizeMm, paper.value);
      byId<HTMLImageElement>("marker-preview").src = `/api/markers/preview.png?${query}`;
      const link = byId<HTMLAnchorElement>("download-markers");
      link.href = `/api/markers/sheet.pdf?${query}`;
      link.download = `markers-${rig.value}.pdf`;
      const layout = await api.placements(rig.value, sizeMm);
      if (this.puppetView === null) this.puppetView = new CharacterView(byId("puppet-view"));
      this.puppetView.showPuppet(layout);
    } catch (error) {
      this.hooks.toast(error instanceof Error ? error.message : String(error), "error");
    }
  }

  // ---- 2: camera calibration ----
  private wireCamera(): void {
    byId("calibrate-camera").addEventListener("click", () => {
      this.attach("setup-video");
      api
        .clearViews()
        .then((state) => this.showViews(state))
        .catch((error: unknown) => this.hooks.toast(String(error), "error"));
      byId<HTMLButtonElement>("capture-view").disabled = false;
      byId<HTMLElement>("camera-result").hidden = true;
    });
    byId("capture-view").addEventListener("click", () => void this.capture());
    byId("solve-camera").addEventListener("click", () => void this.solve());
    byId("view-list").addEventListener("click", (event) => {
      const button = (event.target as HTMLElement).closest<HTMLButtonElement>("[data-testid=drop-view]");
      if (button === null) return;
      api
        .dropView(Number(button.dataset.viewId))
        .then((state) => this.showViews(state))
        .catch((error: unknown) => this.hooks.toast(String(error), "error"));
    });
  }

  private async refreshViews(): Promise<void> {
    this.attach("setup-video");
    try {
      this.showViews(await api.calibrationViews());
      byId<HTMLButtonElement>("capture-view").disabled = false;
    } catch (error) {
      this.hooks.toast(String(error), "error");
    }
  }

  private capturing = false;

  private async capture(): Promise<void> {
    if (this.capturing) return;
    this.capturing = true;
    const button = byId<HTMLButtonElement>("capture-view");
    button.disabled = true;
    try {
      const jpeg = await grabJpeg(byId<HTMLVideoElement>("setup-video"));
      const state = await api.addView(jpeg);
      this.showViews(state);
      await this.drawSnapshot(jpeg, state);
    } catch (error) {
      this.hooks.toast(error instanceof Error ? error.message : String(error), "error");
    } finally {
      this.capturing = false;
      button.disabled = false;
    }
  }

  private showViews(state: CalibrationState): void {
    this.calibration = state;
    const list = byId<HTMLUListElement>("view-list");
    list.replaceChildren(
      ...state.views.map((view, i) => {
        const item = document.createElement("li");
        item.className = "view-item";
        item.dataset.testid = "view-item";
        item.dataset.viewId = String(view.id);
        const poor = view.error_px !== null && view.error_px > 1.0;
        item.classList.toggle("poor", poor);
        item.classList.toggle("latest", view.id === state.added);
        const error = view.error_px === null ? "error after 3 views" : `${view.error_px.toFixed(2)} px`;
        const label = document.createElement("span");
        label.textContent = `view ${i + 1} · ${view.n_corners} corners · ${error}`;
        const drop = document.createElement("button");
        drop.className = "btn small ghost-btn";
        drop.dataset.testid = "drop-view";
        drop.dataset.viewId = String(view.id);
        drop.textContent = "drop";
        item.append(label, drop);
        return item;
      }),
    );
    const covered = Math.round(100 * state.coverage.fraction);
    byId("coverage").textContent =
      `${state.views.length} views · ${covered} % of the picture covered` +
      (state.ready ? "" : ` · ${state.min_views - state.views.length} more to solve`);
    byId<HTMLButtonElement>("solve-camera").disabled = !state.ready;
    this.drawCoverage();
  }

  private drawCoverage(): void {
    const state = this.calibration;
    const canvas = byId<HTMLCanvasElement>("setup-overlay");
    const size = state?.size ?? [640, 480];
    const ctx = fitOverlay(canvas, size[0], size[1]);
    if (ctx === null || state === null) return;
    const [cols, rows] = state.coverage.grid;
    const w = size[0] / cols;
    const h = size[1] / rows;
    for (let r = 0; r < rows; r++) {
      for (let c = 0; c < cols; c++) {
        ctx.fillStyle = state.coverage.cells[r][c] ? "rgba(61, 220, 132, 0.22)" : "rgba(255, 77, 94, 0.10)";
        ctx.fillRect(c * w + 1, r * h + 1, w - 2, h - 2);
      }
    }
  }

  /** The captured frame with the corners the server found in it. */
  private async drawSnapshot(jpeg: Blob, state: CalibrationState): Promise<void> {
    const view = state.views.find((v) => v.id === state.added);
    const canvas = byId<HTMLCanvasElement>("view-snapshot");
    const bitmap = await createImageBitmap(jpeg);
    const ctx = fitOverlay(canvas, bitmap.width, bitmap.height);
    if (ctx === null || view === undefined) return;
    ctx.drawImage(bitmap, 0, 0);
    ctx.fillStyle = "#ffd24d";
    for (const [x, y] of view.corners) {
      ctx.beginPath();
      ctx.arc(x, y, 4, 0, 2 * Math.PI);
      ctx.fill();
    }
  }

  private async solve(): Promise<void> {
    const button = byId<HTMLButtonElement>("solve-camera");
    button.disabled = true;
    const box = byId<HTMLElement>("camera-result");
    try {
      const answer = await api.solveCamera();
      this.probe.solve = answer;
      box.hidden = false;
      box.dataset.verdict = answer.verdict;
      const lines = [`${answer.verdict.toUpperCase()}: ${answer.reason}`];
      if (answer.rms_px !== null && answer.camera) {
        const cam = answer.camera;
        lines.unshift(`RMS reprojection error ${answer.rms_px.toFixed(3)} px over ${answer.views_used} views`);
        lines.push(
          `focal ${cam.focal_length.map((f) => f.toFixed(1)).join(" × ")} px · centre ` +
            `${cam.principal_point.map((c) => c.toFixed(1)).join(", ")} px · ${cam.width}×${cam.height}`,
        );
        lines.push(`Saved ${answer.saved ?? ""}; the live pose now has metric positions.`);
        if (answer.kept_second_camera) {
          lines.push("The second camera's calibration and its place beside camera 0 were kept.");
        }
      }
      box.replaceChildren(
        ...lines.map((text) => {
          const p = document.createElement("p");
          p.textContent = text;
          return p;
        }),
      );
      if (answer.verdict !== "redo") {
        this.render(await api.setup());
        this.hooks.statusChanged(false);
      }
    } catch (error) {
      this.hooks.toast(String(error), "error");
    } finally {
      button.disabled = !(this.calibration?.ready ?? false);
    }
  }

  // ---- 3: puppet calibration ----
  private wirePuppet(): void {
    const start = byId<HTMLButtonElement>("calibrate-puppet");
    const finish = byId<HTMLButtonElement>("finish-puppet");
    const note = byId("puppet-note");
    start.addEventListener("click", () => {
      if (!this.hooks.link.control({ type: "puppet_start", t: nowMs() })) {
        this.hooks.toast("not connected to the studio server", "error");
        return;
      }
      this.puppetRecording = true;
      this.puppetRestarts = 0;
      this.probe.puppet = null;
      this.probe.puppetProgress = null;
      this.probe.puppetSolving = null;
      start.disabled = true;
      finish.disabled = true; // until enough rest and moved frames came (puppetProgress)
      byId("puppet-result").hidden = true;
      byId("puppet-progress").replaceChildren();
      byId("puppet-progress").hidden = true;
      note.textContent = "Hold the rest pose still…";
    });
    finish.addEventListener("click", () => {
      if (!this.puppetRecording) return;
      this.hooks.link.control({ type: "puppet_stop" });
      this.puppetRecording = false;
      finish.disabled = true;
      note.textContent = "Solving bone lengths and marker placements…";
    });
  }

  /**
   * The recording so far (each pose message while it records): the note says what it still
   * needs, each joint's chip turns green once it has moved, and Finish is enabled once
   * there are enough rest and moved frames (counted in frames: a slow machine takes longer).
   */
  puppetProgress(progress: PuppetProgress): void {
    if (!this.puppetRecording) return;
    this.probe.puppetProgress = progress;
    const note = byId("puppet-note");
    const moved = Object.entries(progress.turned);
    const toMove = moved.filter(([, n]) => n < progress.min_turned_frames).map(([name]) => name);
    if (progress.restarts > this.puppetRestarts) {
      // once: while the puppet keeps moving the recording keeps starting again
      if (this.puppetRestarts === 0) {
        this.hooks.toast("The puppet moved before its rest pose was recorded: hold it still again");
      }
      this.puppetRestarts = progress.restarts;
    }
    if (!progress.rest_ended) {
      note.textContent =
        progress.rest_frames >= progress.min_rest_frames && progress.rest_s >= progress.min_rest_s
          ? `Rest pose recorded (${progress.rest_frames} frames): now move each limb in turn.`
          : `Hold the rest pose still… ${progress.rest_frames} frames, ` +
            `${progress.rest_s.toFixed(1)} of ${progress.min_rest_s} s` +
            (this.puppetRestarts > 0 ? " (the puppet moved too early: again)" : "");
    } else if (!progress.ready) {
      note.textContent =
        `Rest pose: ${progress.rest_frames} frames. Move each limb in turn… ` +
        `${progress.moved_frames} of ${progress.min_moved_frames} moved frames`;
    } else {
      note.textContent =
        toMove.length > 0
          ? `Enough to solve (${progress.rest_frames} rest + ${progress.moved_frames} moved frames). ` +
            `Not moved yet: ${toMove.join(", ")}. Move them too, then press Finish.`
          : `Every joint has moved (${progress.rest_frames} rest + ${progress.moved_frames} ` +
            "moved frames): press Finish.";
    }
    const box = byId("puppet-progress");
    box.hidden = false;
    box.replaceChildren(
      ...moved.map(([name, n]) => {
        const chip = document.createElement("span");
        chip.className = n >= progress.min_turned_frames ? "chip done" : "chip";
        chip.dataset.testid = "puppet-joint";
        chip.dataset.joint = name;
        chip.textContent = name;
        chip.title = `moved in ${n} frames`;
        return chip;
      }),
    );
    byId<HTMLButtonElement>("finish-puppet").disabled = !progress.ready;
  }

  /** A message of the live socket for the set-up (``puppet_*``); true if it was one. */
  handleMessage(message: { type: string; [key: string]: unknown }): boolean {
    if (message.type === "puppet_recording") {
      byId("puppet-note").textContent = typeof message.message === "string" ? message.message : "";
      if (message.still_recording === true) {
        // Finish came too early: the recording goes on (puppetProgress enables Finish again)
        this.puppetRecording = true;
      }
      return true;
    }
    if (message.type === "puppet_solving") {
      const fraction = Number(message.fraction);
      this.probe.puppetSolving = fraction;
      const bar = byId<HTMLProgressElement>("puppet-solve");
      bar.hidden = false;
      bar.value = fraction;
      byId("puppet-note").textContent = String(message.message);
      return true;
    }
    if (message.type !== "puppet_calibrated") return false;
    const answer = message as unknown as PuppetAnswer & { type: string };
    this.puppetRecording = false;
    byId("puppet-solve").hidden = true;
    this.probe.puppet = answer;
    byId<HTMLButtonElement>("calibrate-puppet").disabled = false;
    byId<HTMLButtonElement>("finish-puppet").disabled = true;
    byId("puppet-note").textContent = answer.message;
    const box = byId<HTMLElement>("puppet-result");
    box.hidden = false;
    box.dataset.ok = String(answer.ok);
    const rows = (answer.segments ?? []).map((s) => {
      const p = document.createElement("p");
      p.dataset.testid = "puppet-segment";
      p.textContent = `${s.name}: ${s.length_mm_before.toFixed(1)} → ${s.length_mm_after.toFixed(1)} mm`;
      return p;
    });
    const head = document.createElement("p");
    head.textContent = answer.ok
      ? `${answer.rest_frames} rest + ${answer.moved_frames} moved frames; saved ${answer.saved ?? ""}`
      : answer.message;
    box.replaceChildren(head, ...rows);
    this.drawSkeleton(answer);
    if (answer.ok) {
      void api.setup().then((state) => this.render(state));
      this.hooks.statusChanged(true);
    }
    return true;
  }

  private drawSkeleton(answer: PuppetAnswer): void {
    const overlay = answer.overlay;
    const canvas = byId<HTMLCanvasElement>("puppet-overlay");
    if (!overlay) {
      fitOverlay(canvas, 1, 1);
      return;
    }
    const ctx = fitOverlay(canvas, overlay.size[0], overlay.size[1]);
    if (ctx === null) return;
    ctx.lineWidth = 3;
    ctx.strokeStyle = "#3ddc84";
    ctx.fillStyle = "#ffd24d";
    overlay.points.forEach((point, i) => {
      const parent = overlay.parents[i];
      if (parent >= 0) {
        const [px, py] = overlay.points[parent];
        ctx.beginPath();
        ctx.moveTo(px, py);
        ctx.lineTo(point[0], point[1]);
        ctx.stroke();
      }
    });
    for (const [x, y] of overlay.points) {
      ctx.beginPath();
      ctx.arc(x, y, 4, 0, 2 * Math.PI);
      ctx.fill();
    }
  }

  // ---- 4: your character ----
  private wireCharacter(): void {
    const input = byId<HTMLInputElement>("upload-model");
    const select = byId<HTMLSelectElement>("character-select");
    input.addEventListener("change", () => {
      const file = input.files?.[0];
      if (file) void this.upload(file);
      input.value = "";
    });
    select.addEventListener("change", () => void this.showCharacter(select.value));
    byId("use-character").addEventListener("click", () => void this.useCharacter());
    byId("bone-map-body").addEventListener("change", (event) => {
      const target = event.target as HTMLSelectElement;
      const joint = target.dataset.joint;
      if (!joint || this.character === null) return;
      const name = this.character.name;
      api
        .saveBoneMap(name, { [joint]: target.value === "" ? null : target.value })
        .then((info) => this.showMapping(info))
        .catch((error: unknown) => this.message(error instanceof Error ? error.message : String(error), "error"));
    });
  }

  private message(text: string, kind: "ok" | "error"): void {
    const box = byId<HTMLElement>("model-message");
    box.hidden = false;
    box.dataset.kind = kind;
    box.textContent = text;
  }

  private async upload(file: File): Promise<void> {
    this.message(`Uploading ${file.name}…`, "ok");
    try {
      const info = await api.uploadCharacter(file);
      this.probe.uploads += 1;
      const missing = info.mapping.filter((r) => r.status === "missing").map((r) => r.joint);
      const doubtful = info.mapping.filter((r) => r.status === "doubtful").map((r) => r.joint);
      this.message(
        missing.length
          ? `${file.name}: ${info.bones.length} bones; pick the bones for ${missing.join(", ")}`
          : `${file.name}: ${info.bones.length} bones, mapped automatically` +
              (doubtful.length ? `; check ${doubtful.join(", ")}` : ""),
        "ok",
      );
      await this.refreshCharacters(info.name);
    } catch (error) {
      this.probe.uploads += 1;
      this.message(error instanceof Error ? error.message : String(error), "error");
    }
  }

  private async refreshCharacters(selected?: string): Promise<void> {
    try {
      const list = await api.characters();
      const select = byId<HTMLSelectElement>("character-select");
      const chosen = selected ?? (select.value || list.in_use);
      select.replaceChildren(
        ...list.characters.map((name) => {
          const option = document.createElement("option");
          option.value = option.textContent = name;
          option.selected = name === chosen;
          return option;
        }),
      );
      await this.showCharacter(select.value);
    } catch (error) {
      this.hooks.toast(String(error), "error");
    }
  }

  private async showCharacter(name: string): Promise<void> {
    if (!name) return;
    this.showMapping(await api.character(name));
  }

  private mapView: CharacterView | null = null;
  private mapModel = "";

  /** The character in the mapping's 3D view, its mapped bones coloured by status. */
  private async showOnModel(info: CharacterInfo, highlight: string | null = null): Promise<void> {
    if (this.mapView === null) this.mapView = new CharacterView(byId("map-view"));
    if (this.mapModel !== info.name) {
      this.mapModel = info.name;
      await this.mapView.load(`/api/characters/${encodeURIComponent(info.name)}/model.glb`);
    }
    const colours: Record<string, string> = {};
    for (const row of info.mapping) {
      if (row.bone) colours[row.bone] = STATUS_COLOUR[row.status] ?? "#8b93a3";
    }
    this.mapView.markBones(colours, highlight);
  }

  private showMapping(info: CharacterInfo): void {
    this.character = info;
    this.showOnModel(info).catch((error: unknown) => this.hooks.toast(String(error), "error"));
    const body = byId<HTMLTableSectionElement>("bone-map-body");
    body.replaceChildren(
      ...info.mapping.map((row) => {
        const tr = document.createElement("tr");
        tr.dataset.testid = "bone-map-row";
        tr.dataset.joint = row.joint;
        tr.dataset.status = row.status;
        tr.className = `map-${row.status}`;
        const joint = document.createElement("td");
        joint.textContent = row.joint.replace(/_/g, " ") + (row.required ? " *" : "");
        const boneCell = document.createElement("td");
        const select = document.createElement("select");
        select.dataset.joint = row.joint;
        select.dataset.testid = "bone-pick";
        const none = document.createElement("option");
        none.value = "";
        none.textContent = row.automatic ? `automatic (${row.automatic})` : "— none —";
        select.append(none);
        for (const bone of info.bones) {
          const option = document.createElement("option");
          option.value = option.textContent = bone.name;
          option.selected = row.status === "user" && bone.name === row.bone;
          select.append(option);
        }
        boneCell.append(select);
        const status = document.createElement("td");
        status.textContent = {
          ok: "ok",
          doubtful: "doubtful: check",
          user: "your choice",
          missing: "missing: pick a bone",
          unmapped: "not found (optional)",
        }[row.status];
        tr.append(joint, boneCell, status);
        tr.addEventListener("mouseenter", () => {
          tr.classList.add("hover");
          void this.showOnModel(info, row.bone);
        });
        tr.addEventListener("mouseleave", () => tr.classList.remove("hover"));
        return tr;
      }),
    );
    const use = byId<HTMLButtonElement>("use-character");
    use.disabled = !info.complete;
    use.textContent = info.in_use ? "In use" : "Use this character";
  }

  private async useCharacter(): Promise<void> {
    if (this.character === null) return;
    try {
      const info = await api.useCharacter(this.character.name);
      this.showMapping(info);
      this.render(await api.setup());
      this.hooks.characterChanged(info.name);
      this.message(`${info.name} now follows the puppet, and plays and exports the motions.`, "ok");
    } catch (error) {
      this.message(error instanceof Error ? error.message : String(error), "error");
    }
  }
}
