// three.js side of puppetcap's interop tests (tests/interop/test_interop.py).
// window.puppetcapProbe(url, nodes, times) loads a GLB with GLTFLoader, as an app would, and
// returns: the clips (name, duration, track count), the world position of each glTF node
// index in `nodes` as the file opens (no clip applied) and at each time in `times` (seconds)
// while the FIRST clip plays, the bone and skinned-mesh counts, and three.js's revision.
// Positions are three.js world coordinates: glTF's, metres, +Y up.
import * as THREE from "three";
import { GLTFLoader } from "three/examples/jsm/loaders/GLTFLoader.js";

async function puppetcapProbe(url, nodes, times) {
  const gltf = await new GLTFLoader().loadAsync(url);
  const scene = gltf.scene;
  const byNode = new Map();
  scene.traverse((object) => {
    const found = gltf.parser.associations.get(object);
    if (found && found.nodes !== undefined && !byNode.has(found.nodes)) {
      byNode.set(found.nodes, object);
    }
  });
  const worldPositions = () => {
    scene.updateMatrixWorld(true);
    return nodes.map((index) => {
      const object = byNode.get(index);
      if (object === undefined) return null;
      const p = object.getWorldPosition(new THREE.Vector3());
      return [p.x, p.y, p.z];
    });
  };
  const opened = worldPositions();
  const sampled = [];
  if (gltf.animations.length > 0) {
    const mixer = new THREE.AnimationMixer(scene);
    const action = mixer.clipAction(gltf.animations[0]);
    action.setLoop(THREE.LoopOnce, 1);
    action.clampWhenFinished = true;
    action.play();
    for (const t of times) {
      mixer.setTime(t);
      sampled.push(worldPositions());
    }
  }
  let bones = 0;
  let skinnedMeshes = 0;
  scene.traverse((object) => {
    if (object.isBone) bones += 1;
    if (object.isSkinnedMesh) skinnedMeshes += 1;
  });
  return {
    clips: gltf.animations.map((clip) => ({
      name: clip.name,
      duration: clip.duration,
      tracks: clip.tracks.length,
    })),
    opened,
    sampled,
    bones,
    skinnedMeshes,
    revision: THREE.REVISION,
  };
}

window.puppetcapProbe = puppetcapProbe;
