// The joints panel: a schematic of the puppet (rest pose, seen from the camera) and a list, each
// joint coloured by its state (observed = seen, inferred, predicted, unknown).
import type { JointPose, JointState, RigSegment, Vec3 } from "./api";
import { STATE_COLOURS } from "./overlay";

const SVG_NS = "http://www.w3.org/2000/svg";
export const STATE_LABELS: Record<JointState, string> = {
  observed: "seen",
  inferred: "inferred",
  predicted: "predicted",
  unknown: "unknown",
};

interface Placed {
  name: string;
  parent: string | null;
  start: Vec3;
  end: Vec3;
}

function place(segments: RigSegment[]): Placed[] {
  const byName = new Map(segments.map((s) => [s.name, s]));
  const starts = new Map<string, Vec3>();
  const startOf = (segment: RigSegment): Vec3 => {
    const known = starts.get(segment.name);
    if (known) return known;
    const local = segment.position ?? [0, 0, 0];
    const parent = segment.parent ? byName.get(segment.parent) : undefined;
    const base: Vec3 = parent ? startOf(parent) : [0, 0, 0];
    const start: Vec3 = [base[0] + local[0], base[1] + local[1], base[2] + local[2]];
    starts.set(segment.name, start);
    return start;
  };
  return segments.map((segment) => {
    const start = startOf(segment);
    const d = segment.direction ?? [0, 1, 0];
    const length = segment.length ?? 0;
    const end: Vec3 = [start[0] + d[0] * length, start[1] + d[1] * length, start[2] + d[2] * length];
    return { name: segment.name, parent: segment.parent, start, end };
  });
}

export class JointsPanel {
  private list: HTMLUListElement;
  private svg: SVGSVGElement;
  private rows = new Map<string, HTMLLIElement>();
  private dots = new Map<string, SVGCircleElement>();
  private states = new Map<string, JointState>();

  constructor(list: HTMLUListElement, svg: SVGSVGElement) {
    this.list = list;
    this.svg = svg;
  }

  build(jointNames: string[], segments: (RigSegment | string)[]): void {
    this.list.replaceChildren();
    this.rows.clear();
    for (const name of jointNames) {
      const row = document.createElement("li");
      row.setAttribute("data-testid", `joint-state-${name}`);
      row.dataset.state = "unknown";
      const dot = document.createElement("i");
      dot.className = "state-dot unknown";
      const label = document.createElement("span");
      label.className = "joint-name";
      label.textContent = name.replaceAll("_", " ");
      const state = document.createElement("span");
      state.className = "joint-state";
      state.textContent = STATE_LABELS.unknown;
      row.append(dot, label, state);
      this.list.append(row);
      this.rows.set(name, row);
      this.states.set(name, "unknown");
    }
    this.buildSchematic(jointNames, segments);
  }

  private buildSchematic(jointNames: string[], segments: (RigSegment | string)[]): void {
    this.svg.replaceChildren();
    this.dots.clear();
    const geometric = segments.filter(
      (s): s is RigSegment => typeof s !== "string" && Array.isArray(s.position),
    );
    if (geometric.length === 0) {
      this.svg.style.display = "none";
      return;
    }
    this.svg.style.display = "";
    const placed = place(geometric);
    const xs = placed.flatMap((p) => [p.start[0], p.end[0]]);
    const ys = placed.flatMap((p) => [p.start[1], p.end[1]]);
    const cx = (Math.max(...xs) + Math.min(...xs)) / 2;
    const cy = (Math.max(...ys) + Math.min(...ys)) / 2;
    const span = Math.max(Math.max(...xs) - Math.min(...xs), Math.max(...ys) - Math.min(...ys), 1e-6);
    const scale = 1.6 / span;
    // Seen from the camera: the puppet's left (+x) is on the right of the picture, +y is up.
    const project = (p: Vec3): [number, number] => [(p[0] - cx) * scale, -(p[1] - cy) * scale];
    for (const p of placed) {
      const [x1, y1] = project(p.start);
      const [x2, y2] = project(p.end);
      const line = document.createElementNS(SVG_NS, "line");
      line.setAttribute("x1", String(x1));
      line.setAttribute("y1", String(y1));
      line.setAttribute("x2", String(x2));
      line.setAttribute("y2", String(y2));
      line.setAttribute("class", "bone");
      this.svg.append(line);
    }
    const jointSet = new Set(jointNames);
    for (const p of placed) {
      if (!jointSet.has(p.name)) continue;
      const [x, y] = project(p.start);
      const dot = document.createElementNS(SVG_NS, "circle");
      dot.setAttribute("cx", String(x));
      dot.setAttribute("cy", String(y));
      dot.setAttribute("r", "0.075");
      dot.setAttribute("fill", STATE_COLOURS.unknown);
      dot.setAttribute("class", "joint");
      const title = document.createElementNS(SVG_NS, "title");
      title.textContent = p.name;
      dot.append(title);
      this.svg.append(dot);
      this.dots.set(p.name, dot);
    }
  }

  update(joints: JointPose[]): void {
    for (const joint of joints) {
      if (this.states.get(joint.name) === joint.state) continue;
      this.states.set(joint.name, joint.state);
      const row = this.rows.get(joint.name);
      if (row) {
        row.dataset.state = joint.state;
        (row.firstElementChild as HTMLElement).className = `state-dot ${joint.state}`;
        (row.lastElementChild as HTMLElement).textContent = STATE_LABELS[joint.state] ?? joint.state;
      }
      this.dots.get(joint.name)?.setAttribute("fill", STATE_COLOURS[joint.state] ?? "#888");
    }
  }

  stateOf(name: string | null | undefined): JointState | undefined {
    return name ? this.states.get(name) : undefined;
  }
}
