// The 3D view: the character (GET /api/model.glb) in a lit scene. The page only applies the bone
// rotations the server sends (local, three.js quaternion order x, y, z, w); it computes no pose.
// A second, translucent copy of the character shows the take's poses as a ghost.
import * as THREE from "three";
import { OrbitControls } from "three/examples/jsm/controls/OrbitControls.js";
import { GLTFLoader } from "three/examples/jsm/loaders/GLTFLoader.js";
import * as SkeletonUtils from "three/examples/jsm/utils/SkeletonUtils.js";
import type { QuatXYZW, Vec3 } from "./api";

/** The puppet at rest for the marker step (GET /api/markers/placements, the rig's segments). */
export interface PuppetLayout {
  segments: { start: Vec3; end: Vec3 }[];
  markers: { marker_id: number; size_mm: number; world_from_marker: number[][] }[];
}

interface Rig {
  root: THREE.Object3D;
  bones: Map<string, THREE.Object3D>;
  rest: Map<string, { quaternion: THREE.Quaternion; position: THREE.Vector3 }>;
}

function collectBones(root: THREE.Object3D): Rig {
  const bones = new Map<string, THREE.Object3D>();
  const rest = new Map<string, { quaternion: THREE.Quaternion; position: THREE.Vector3 }>();
  root.traverse((node) => {
    // the glTF node's own name (three.js strips ":", "." and "/" from node.name: Mixamo's
    // "mixamorig:Hips" becomes "mixamorigHips"); the server names bones as the file does
    const stored: unknown = node.userData.name;
    const name = typeof stored === "string" && stored ? stored : node.name;
    if (name && !bones.has(name)) {
      bones.set(name, node);
      rest.set(name, { quaternion: node.quaternion.clone(), position: node.position.clone() });
    }
  });
  return { root, bones, rest };
}

function findFoot(rig: Rig, side: "left" | "right"): THREE.Object3D | null {
  const s = side === "left" ? "l" : "r";
  const patterns = [
    new RegExp(`^${side}[_ .-]?(foot|ankle)$`, "i"),
    new RegExp(`(foot|ankle)[_ .-]?${side}$`, "i"),
    new RegExp(`(foot|ankle)[_ .-]?${s}$`, "i"),
    new RegExp(`^${s}[_ .-]?(foot|ankle)$`, "i"),
    new RegExp(`${side}.*(foot|ankle)|(foot|ankle).*${side}`, "i"),
  ];
  for (const pattern of patterns) {
    for (const [name, node] of rig.bones) {
      if (pattern.test(name) && !/toe|end/i.test(name)) return node;
    }
  }
  return null;
}


export class CharacterView {
  private minFrameMs = 32;
  /** Whether WebGL runs in software (no GPU). */
  readonly software: boolean;
  readonly renderer: THREE.WebGLRenderer;
  private scene = new THREE.Scene();
  private camera = new THREE.PerspectiveCamera(35, 1, 0.01, 200);
  private controls: OrbitControls;
  private canvas: HTMLCanvasElement;
  private character: Rig | null = null;
  private ghost: Rig | null = null;
  private contactDiscs: { left: THREE.Mesh; right: THREE.Mesh } | null = null;
  private feet: { left: THREE.Object3D | null; right: THREE.Object3D | null } = {
    left: null,
    right: null,
  };
  private dirty = true;
  private lastRender = 0;
  private height = 1.7;
  private ground: THREE.Object3D[] = [];
  /** Frames rendered so far (the tests read it to know the view is alive). */
  renders = 0;
  /** Milliseconds per render of the scene (last 200). */
  readonly renderMs: number[] = [];

  constructor(canvas: HTMLCanvasElement) {
    this.canvas = canvas;
    // Without a GPU (SwiftShader, llvmpipe: a headless browser, a VM) every pixel is shaded
    // on the CPU the tracker needs too: draw fewer pixels, less often, without multisampling.
    this.software = softwareWebGL();
    this.renderer = new THREE.WebGLRenderer({
      canvas,
      antialias: !this.software,
      preserveDrawingBuffer: true,
      powerPreference: "low-power",
    });
    this.renderer.setPixelRatio(this.software ? 0.5 : Math.min(window.devicePixelRatio || 1, 1.5));
    if (this.software) this.minFrameMs = 66;
    this.renderer.outputColorSpace = THREE.SRGBColorSpace;
    this.renderer.toneMapping = THREE.ACESFilmicToneMapping;
    this.renderer.toneMappingExposure = 1.05;

    this.scene.background = new THREE.Color("#14171c");
    this.scene.fog = new THREE.Fog("#14171c", 6, 16);
    const hemisphere = new THREE.HemisphereLight("#dfe8ff", "#2a2620", 1.1);
    this.scene.add(hemisphere);
    const key = new THREE.DirectionalLight("#ffffff", 2.2);
    key.position.set(2.5, 4, 3);
    this.scene.add(key);
    const rim = new THREE.DirectionalLight("#7fb2ff", 1.2);
    rim.position.set(-3, 2.5, -3);
    this.scene.add(rim);

    const floor = new THREE.Mesh(
      new THREE.CircleGeometry(60, 64),
      new THREE.MeshLambertMaterial({ color: "#1d2128" }),
    );
    floor.rotation.x = -Math.PI / 2;
    this.scene.add(floor);
    this.ground.push(floor);
    const grid = new THREE.GridHelper(24, 48, "#3a4250", "#272c35");
    (grid.material as THREE.Material).transparent = true;
    (grid.material as THREE.Material).opacity = 0.7;
    grid.position.y = 0.001;
    this.scene.add(grid);
    this.ground.push(grid);

    this.camera.position.set(2.6, 1.6, 4.2);
    this.controls = new OrbitControls(this.camera, canvas);
    this.controls.target.set(0, 0.9, 0);
    this.controls.enableDamping = false;
    this.controls.addEventListener("change", () => (this.dirty = true));
    this.controls.update();

    new ResizeObserver(() => this.resize()).observe(canvas.parentElement ?? canvas);
    this.resize();
    const loop = (time: number): void => {
      // Render on change only, at most 30 times a second: the page shares the CPU with the server.
      if (this.dirty && time - this.lastRender >= this.minFrameMs) {
        const started = performance.now();
        this.updateContacts();
        this.renderer.render(this.scene, this.camera);
        this.renderMs.push(performance.now() - started);
        if (this.renderMs.length > 200) this.renderMs.shift();
        this.lastRender = time;
        this.dirty = false;
        this.renders += 1;
      }
      requestAnimationFrame(loop);
    };
    requestAnimationFrame(loop);
  }

  /** Remove the character (and its ghost and contact discs) from the scene. */
  unload(): void {
    for (const rig of [this.character, this.ghost]) {
      if (rig) this.scene.remove(rig.root);
    }
    if (this.contactDiscs) {
      this.scene.remove(this.contactDiscs.left);
      this.scene.remove(this.contactDiscs.right);
    }
    this.character = null;
    this.ghost = null;
    this.contactDiscs = null;
    this.feet = { left: null, right: null };
    this.dirty = true;
  }

  private puppet: THREE.Group | null = null;

  /**
   * Show the puppet (its segments as blocks) with each marker where it goes, labelled with its
   * id, in place of the character; `null` hides it. Rig frame: metres, y up.
   */
  showPuppet(puppet: PuppetLayout | null): void {
    if (this.puppet) {
      this.scene.remove(this.puppet);
      this.puppet = null;
    }
    const visible = puppet === null;
    if (this.character) this.character.root.visible = visible;
    if (puppet === null) {
      this.dirty = true;
      return;
    }
    const group = new THREE.Group();
    const wood = new THREE.MeshStandardMaterial({ color: "#b88a5a", roughness: 0.8 });
    let top = 0;
    for (const seg of puppet.segments) {
      const start = new THREE.Vector3(...seg.start);
      const end = new THREE.Vector3(...seg.end);
      const length = Math.max(start.distanceTo(end), 1e-3);
      const block = new THREE.Mesh(new THREE.BoxGeometry(0.03, length, 0.025), wood);
      block.position.copy(start).add(end).multiplyScalar(0.5);
      block.quaternion.setFromUnitVectors(
        new THREE.Vector3(0, 1, 0),
        end.clone().sub(start).normalize(),
      );
      group.add(block);
      top = Math.max(top, start.y, end.y);
    }
    for (const marker of puppet.markers) {
      const canvas = document.createElement("canvas");
      canvas.width = canvas.height = 64;
      const ctx = canvas.getContext("2d");
      if (ctx === null) continue;
      ctx.fillStyle = "#ffffff";
      ctx.fillRect(0, 0, 64, 64);
      ctx.fillStyle = "#000000";
      ctx.fillRect(6, 6, 52, 52);
      ctx.fillStyle = "#ffffff";
      ctx.font = "bold 30px sans-serif";
      ctx.textAlign = "center";
      ctx.textBaseline = "middle";
      ctx.fillText(String(marker.marker_id), 32, 34);
      const side = marker.size_mm / 1000;
      const square = new THREE.Mesh(
        new THREE.PlaneGeometry(side * 1.25, side * 1.25),
        new THREE.MeshBasicMaterial({ map: new THREE.CanvasTexture(canvas), side: THREE.DoubleSide }),
      );
      // row-major 4x4 from the server; fromArray reads column-major
      const m = new THREE.Matrix4().fromArray(marker.world_from_marker.flat()).transpose();
      square.applyMatrix4(m);
      // a hair in front of its face, so the block does not hide it
      square.translateZ(0.014);
      group.add(square);
    }
    const scale = (0.9 * this.height) / Math.max(top, 1e-3);
    group.scale.setScalar(scale);
    this.scene.add(group);
    this.puppet = group;
    this.dirty = true;
  }

  private marks: THREE.Group | null = null;

  /**
   * Mark bones with coloured dots drawn through the mesh ({bone name: CSS colour}); the one
   * named `highlight` is drawn larger.
   */
  markBones(colours: Record<string, string>, highlight: string | null = null): void {
    if (this.marks) this.scene.remove(this.marks);
    this.marks = null;
    if (this.character === null) return;
    const group = new THREE.Group();
    const position = new THREE.Vector3();
    this.character.root.updateMatrixWorld(true);
    for (const [name, colour] of Object.entries(colours)) {
      const node = this.character.bones.get(name);
      if (!node) continue;
      node.getWorldPosition(position);
      const radius = this.height * (name === highlight ? 0.035 : 0.018);
      const dot = new THREE.Mesh(
        new THREE.SphereGeometry(radius, 12, 8),
        new THREE.MeshBasicMaterial({ color: colour, depthTest: false, transparent: true }),
      );
      dot.renderOrder = 5;
      dot.position.copy(position);
      group.add(dot);
    }
    this.scene.add(group);
    this.marks = group;
    this.dirty = true;
  }

  async load(url: string): Promise<string[]> {
    if (this.marks) this.scene.remove(this.marks);
    this.marks = null;
    this.unload();
    const gltf = await new GLTFLoader().loadAsync(url);
    const model = gltf.scene;
    model.traverse((node) => {
      const mesh = node as THREE.Mesh;
      if (mesh.isMesh) mesh.frustumCulled = false;
    });
    this.scene.add(model);
    this.character = collectBones(model);

    const box = new THREE.Box3().setFromObject(model);
    const size = box.getSize(new THREE.Vector3());
    this.height = Math.max(size.y, 1e-3);
    // Stand the character on the floor, centred.
    model.position.x -= (box.min.x + box.max.x) / 2;
    model.position.z -= (box.min.z + box.max.z) / 2;
    model.position.y -= box.min.y;
    this.frame();

    const ghostRoot = SkeletonUtils.clone(model);
    const ghostMaterial = new THREE.MeshStandardMaterial({
      color: "#7cc4ff",
      transparent: true,
      opacity: 0.28,
      depthWrite: false,
      roughness: 0.6,
      emissive: "#1d4f80",
    });
    ghostRoot.traverse((node) => {
      const mesh = node as THREE.Mesh;
      if (mesh.isMesh) {
        mesh.material = ghostMaterial;
        mesh.renderOrder = 2;
      }
    });
    ghostRoot.visible = false;
    this.scene.add(ghostRoot);
    this.ghost = collectBones(ghostRoot);

    const disc = (): THREE.Mesh => {
      const mesh = new THREE.Mesh(
        new THREE.RingGeometry(0.05 * this.height, 0.085 * this.height, 40),
        new THREE.MeshBasicMaterial({ color: "#ffb347", transparent: true, opacity: 0.9 }),
      );
      mesh.rotation.x = -Math.PI / 2;
      mesh.visible = false;
      this.scene.add(mesh);
      return mesh;
    };
    this.contactDiscs = { left: disc(), right: disc() };
    this.feet = { left: findFoot(this.character, "left"), right: findFoot(this.character, "right") };
    this.dirty = true;
    return [...this.character.bones.keys()];
  }

  /** Put the camera where the whole character is in view. */
  frame(): void {
    const h = this.height;
    // The scene is laid out for a 1.7-unit character; scale it to this one's units.
    for (const node of this.ground) node.scale.setScalar(h / 1.7);
    const fog = this.scene.fog as THREE.Fog;
    fog.near = h * 3.5;
    fog.far = h * 10;
    this.controls.target.set(0, h * 0.52, 0);
    this.camera.position.set(h * 1.25, h * 0.95, h * 2.6);
    this.camera.near = h / 100;
    this.camera.far = h * 100;
    this.camera.updateProjectionMatrix();
    this.controls.update();
    this.dirty = true;
  }

  private resize(): void {
    const parent = this.canvas.parentElement;
    if (parent === null) return;
    const width = Math.max(1, parent.clientWidth);
    const height = Math.max(1, parent.clientHeight);
    this.renderer.setSize(width, height, false);
    this.camera.aspect = width / height;
    this.camera.updateProjectionMatrix();
    this.dirty = true;
  }

  /** Apply local bone rotations {name: [x, y, z, w]}; bones not named keep their last rotation. */
  applyBones(bones: Record<string, QuatXYZW>, target: "character" | "ghost" = "character"): void {
    const rig = target === "character" ? this.character : this.ghost;
    if (rig === null) return;
    for (const name in bones) {
      const node = rig.bones.get(name);
      const q = bones[name];
      if (node && q.length === 4) node.quaternion.set(q[0], q[1], q[2], q[3]);
    }
    this.dirty = true;
  }

  /** Apply one frame of an animation: rotations in `names` order, optional root position. */
  applyFrame(
    names: string[],
    rotations: QuatXYZW[],
    rootPosition: Vec3 | null,
    target: "character" | "ghost" = "character",
  ): void {
    const rig = target === "character" ? this.character : this.ghost;
    if (rig === null) return;
    for (let i = 0; i < names.length && i < rotations.length; i++) {
      const node = rig.bones.get(names[i]);
      const q = rotations[i];
      if (node) node.quaternion.set(q[0], q[1], q[2], q[3]);
    }
    if (rootPosition !== null && names.length > 0) {
      rig.bones.get(names[0])?.position.set(rootPosition[0], rootPosition[1], rootPosition[2]);
    }
    this.dirty = true;
  }

  /** Back to the rest pose (root position included). */
  resetPose(target: "character" | "ghost" = "character"): void {
    const rig = target === "character" ? this.character : this.ghost;
    if (rig === null) return;
    for (const [name, rest] of rig.rest) {
      if (name === rig.root.name) continue;
      const node = rig.bones.get(name);
      if (node) {
        node.quaternion.copy(rest.quaternion);
        node.position.copy(rest.position);
      }
    }
    this.dirty = true;
  }

  setGhostVisible(visible: boolean): void {
    if (this.ghost) this.ghost.root.visible = visible;
    this.dirty = true;
  }

  private contacts = { left: false, right: false, shown: false };

  setContacts(left: boolean, right: boolean, shown: boolean): void {
    this.contacts = { left, right, shown };
    this.dirty = true;
  }

  private updateContacts(): void {
    if (this.contactDiscs === null) return;
    const position = new THREE.Vector3();
    for (const side of ["left", "right"] as const) {
      const disc = this.contactDiscs[side];
      const foot = this.feet[side];
      disc.visible = this.contacts.shown && foot !== null;
      if (!disc.visible || foot === null) continue;
      foot.getWorldPosition(position);
      disc.position.set(position.x, 0.004, position.z);
      const on = this.contacts[side];
      const material = disc.material as THREE.MeshBasicMaterial;
      material.color.set(on ? "#ffb347" : "#556070");
      material.opacity = on ? 0.95 : 0.35;
    }
  }
}

/** Whether WebGL here is rasterised on the CPU (SwiftShader, llvmpipe), probed on a spare canvas. */
function softwareWebGL(): boolean {
  const gl = document.createElement("canvas").getContext("webgl2");
  if (gl === null) return true;
  const info = gl.getExtension("WEBGL_debug_renderer_info");
  const name = info ? String(gl.getParameter(info.UNMASKED_RENDERER_WEBGL)) : "";
  gl.getExtension("WEBGL_lose_context")?.loseContext();
  return /swiftshader|llvmpipe|software/i.test(name);
}
