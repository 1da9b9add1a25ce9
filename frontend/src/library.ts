// The takes list (name, replay, rename, delete) and the Find results (top-k with class,
// description, score, frames and an animated thumbnail; arrows and Enter work on the list).
import { api, type SearchAnswer, type SearchResult, type Take } from "./api";

function el<K extends keyof HTMLElementTagNameMap>(
  tag: K,
  className?: string,
  text?: string,
): HTMLElementTagNameMap[K] {
  const node = document.createElement(tag);
  if (className) node.className = className;
  if (text !== undefined) node.textContent = text;
  return node;
}

function formatWhen(created: string): string {
  const date = new Date(created);
  if (Number.isNaN(date.getTime())) return created;
  return date.toLocaleString(undefined, {
    month: "short",
    day: "numeric",
    hour: "2-digit",
    minute: "2-digit",
  });
}

export class TakeList {
  private list: HTMLUListElement;
  takes: Take[] = [];
  selected: string | null = localStorage.getItem("puppetcap.selectedTake");
  onSelect: (take: Take | null) => void = () => undefined;
  onReplay: (take: Take) => void = () => undefined;
  onError: (message: string) => void = () => undefined;
  /** The take whose delete button was pressed once (kept across re-renders of the list). */
  private armedTake: string | null = null;
  private armTimer = 0;

  constructor(list: HTMLUListElement) {
    this.list = list;
  }

  async refresh(select?: string): Promise<void> {
    this.takes = await api.takes();
    this.takes.sort((a, b) => (a.created < b.created ? 1 : a.created > b.created ? -1 : 0));
    if (select !== undefined) this.selected = select;
    if (!this.takes.some((t) => t.id === this.selected)) this.selected = this.takes[0]?.id ?? null;
    this.render();
    this.onSelect(this.current());
  }

  current(): Take | null {
    return this.takes.find((t) => t.id === this.selected) ?? null;
  }

  select(id: string): void {
    this.selected = id;
    localStorage.setItem("puppetcap.selectedTake", id);
    for (const item of this.list.children) {
      const li = item as HTMLElement;
      li.classList.toggle("selected", li.dataset.takeId === id);
      li.setAttribute("aria-selected", String(li.dataset.takeId === id));
    }
    this.onSelect(this.current());
  }

  private render(): void {
    this.list.replaceChildren();
    if (this.takes.length === 0) {
      this.list.append(el("li", "empty", "No takes yet: press R to record, or Space for key poses."));
      return;
    }
    for (const take of this.takes) this.list.append(this.item(take));
  }

  private item(take: Take): HTMLLIElement {
    const li = el("li", "take");
    li.setAttribute("data-testid", "take-item");
    li.dataset.takeId = take.id;
    li.dataset.mode = take.mode;
    li.tabIndex = 0;
    li.classList.toggle("selected", take.id === this.selected);
    const badge = el("span", `mode ${take.mode}`, take.mode === "keyframe" ? "KEY" : "CONT");
    const name = el("span", "take-name", take.name);
    name.title = "double-click to rename";
    const meta = el(
      "span",
      "take-meta",
      take.mode === "keyframe"
        ? `${take.n_frames} poses · ${formatWhen(take.created)}`
        : `${take.duration_s.toFixed(1)} s · ${take.n_frames} frames · ${formatWhen(take.created)}`,
    );
    const text = el("div", "take-text");
    text.append(name, meta);
    const replay = el("button", "btn icon small", "▶");
    replay.title = "replay on the character";
    replay.setAttribute("data-testid", "take-replay");
    const rename = el("button", "btn icon small", "✎");
    rename.title = "rename";
    rename.setAttribute("data-testid", "take-rename");
    const remove = el("button", "btn icon small danger", "✕");
    remove.title = "delete";
    remove.setAttribute("data-testid", "take-delete");
    li.append(badge, text, replay, rename, remove);

    li.addEventListener("click", () => this.select(take.id));
    replay.addEventListener("click", (event) => {
      event.stopPropagation();
      this.select(take.id);
      this.onReplay(take);
    });
    const startRename = (event: Event): void => {
      event.stopPropagation();
      this.rename(take, name);
    };
    rename.addEventListener("click", startRename);
    name.addEventListener("dblclick", startRename);
    const showArmed = (on: boolean): void => {
      remove.textContent = on ? "delete?" : "✕";
      remove.classList.toggle("armed", on);
    };
    showArmed(take.id === this.armedTake);
    remove.addEventListener("click", (event) => {
      event.stopPropagation();
      if (this.armedTake !== take.id) {
        this.armedTake = take.id;
        showArmed(true);
        window.clearTimeout(this.armTimer);
        this.armTimer = window.setTimeout(() => {
          this.armedTake = null;
          this.list
            .querySelectorAll<HTMLElement>(".armed")
            .forEach((button) => {
              button.textContent = "✕";
              button.classList.remove("armed");
            });
        }, 5000);
        return;
      }
      window.clearTimeout(this.armTimer);
      this.armedTake = null;
      api
        .deleteTake(take.id)
        .then(() => this.refresh())
        .catch((error: unknown) => this.onError(String(error)));
    });
    return li;
  }

  private rename(take: Take, nameEl: HTMLElement): void {
    const input = el("input", "text inline");
    input.value = take.name;
    input.setAttribute("data-testid", "take-rename-input");
    nameEl.replaceWith(input);
    input.focus();
    input.select();
    let finished = false;
    const finish = (save: boolean): void => {
      if (finished) return;
      finished = true;
      const value = input.value.trim();
      if (!save || value === "" || value === take.name) {
        input.replaceWith(nameEl);
        return;
      }
      api
        .renameTake(take.id, value)
        .then(() => this.refresh())
        .catch((error: unknown) => {
          input.replaceWith(nameEl);
          this.onError(String(error));
        });
    };
    input.addEventListener("keydown", (event) => {
      event.stopPropagation();
      if (event.key === "Enter") finish(true);
      if (event.key === "Escape") finish(false);
    });
    input.addEventListener("blur", () => finish(true));
    input.addEventListener("click", (event) => event.stopPropagation());
  }
}

export class ResultList {
  private list: HTMLUListElement;
  private info: HTMLElement;
  results: SearchResult[] = [];
  active = -1;
  picked: string | null = null;
  onPick: (result: SearchResult) => void = () => undefined;

  constructor(list: HTMLUListElement, info: HTMLElement) {
    this.list = list;
    this.info = info;
    list.addEventListener("keydown", (event) => {
      if (this.results.length === 0) return;
      if (event.key === "ArrowDown" || event.key === "ArrowUp") {
        event.preventDefault();
        event.stopPropagation();
        const step = event.key === "ArrowDown" ? 1 : -1;
        const next = Math.min(this.results.length - 1, Math.max(0, this.active + step));
        this.highlight(next, true);
      } else if (event.key === "Enter") {
        event.preventDefault();
        event.stopPropagation();
        if (this.active >= 0) this.pick(this.active);
      }
    });
  }

  clear(message: string): void {
    this.results = [];
    this.active = -1;
    this.list.replaceChildren(el("li", "empty", message));
  }

  searching(take: Take): void {
    this.info.textContent = "";
    this.list.replaceChildren(el("li", "empty searching", `Searching “${take.name}” (${take.mode})…`));
  }

  show(answer: SearchAnswer, shownMs: number): void {
    this.results = answer.results;
    this.active = -1;
    this.picked = null;
    this.info.textContent = `${answer.results.length} results · ${answer.mode} · ${Math.round(shownMs)} ms`;
    this.info.dataset.elapsedMs = String(answer.elapsed_ms);
    this.list.replaceChildren();
    if (answer.results.length === 0) {
      this.list.append(el("li", "empty", "No match in the database."));
      return;
    }
    answer.results.forEach((result, index) => this.list.append(this.item(result, index)));
    this.highlight(0, false);
    this.list.focus({ preventScroll: true });
  }

  private item(result: SearchResult, index: number): HTMLLIElement {
    const li = el("li", "result");
    li.setAttribute("data-testid", "result-item");
    li.dataset.class = result.class;
    li.dataset.motionId = String(result.motion_id);
    li.dataset.resultId = result.id;
    li.dataset.rank = String(result.rank);
    const thumb = el("img", "thumb");
    thumb.alt = `${result.class} ${result.motion_id}`;
    thumb.loading = "lazy";
    thumb.src = api.thumbnailUrl(result.id);
    thumb.addEventListener("error", () => thumb.classList.add("broken"));
    const rank = el("span", "rank", String(result.rank));
    const head = el("div", "result-head");
    head.append(
      el("span", "class-tag", result.class),
      el("span", "motion-id", String(result.motion_id)),
    );
    const description = el("div", "description", result.description);
    description.title = result.description;
    const [start, end] = result.frames;
    const meta = el(
      "div",
      "result-meta",
      `score ${result.score.toFixed(3)} · frames ${start}–${end} · ${((end - start) / result.fps).toFixed(1)} s`,
    );
    const text = el("div", "result-text");
    text.append(head, description, meta);
    li.append(rank, thumb, text);
    li.addEventListener("click", () => {
      this.highlight(index, false);
      this.pick(index);
    });
    return li;
  }

  private highlight(index: number, scroll: boolean): void {
    this.active = index;
    [...this.list.children].forEach((child, i) => child.classList.toggle("active", i === index));
    if (scroll) (this.list.children[index] as HTMLElement | undefined)?.scrollIntoView({ block: "nearest" });
  }

  private pick(index: number): void {
    const result = this.results[index];
    if (!result) return;
    this.picked = result.id;
    [...this.list.children].forEach((child, i) => child.classList.toggle("picked", i === index));
    this.onPick(result);
  }
}
