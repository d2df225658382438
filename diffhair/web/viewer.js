// diffhair's web viewer: the exported hair (hair.glb: skinned, VRMC_springBone, MToon) loaded by
// three-vrm, framed as `diffhair render` frames the style (config.json: diffhair's camera in the
// file's metres), swaying in a wind: the head bone turns back and forth and the springs follow.
// Drag to orbit; ?still holds the rest pose. window.diffhair.ready is set once the first frames are drawn (the tests wait on it).
import * as THREE from "three";
import { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";
import { OrbitControls } from "three/addons/controls/OrbitControls.js";
import { VRMLoaderPlugin } from "@pixiv/three-vrm";

window.diffhair = { ready: false, frames: 0 };
const config = await (await fetch("config.json")).json();
if (new URLSearchParams(location.search).has("still")) config.wind = false;  // ?still: no wind (the rest pose)
const { width, height, camera: cam } = config;

const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(1);
renderer.setSize(width, height);
renderer.outputColorSpace = THREE.SRGBColorSpace;
document.body.appendChild(renderer.domElement);

const scene = new THREE.Scene();
scene.background = new THREE.Color().setRGB(...config.background, THREE.SRGBColorSpace);
const sun = new THREE.DirectionalLight(0xffffff, config.light_intensity);
sun.position.set(...config.light_direction);
scene.add(sun);

// diffhair's pinhole (rows of the rotation: right, down, forward) as a three.js camera (right,
// up, backward), with the principal point off centre where the framing puts it.
const camera = new THREE.PerspectiveCamera();
const [x, y, z] = cam.rotation.map((r) => new THREE.Vector3(...r));
camera.position.set(...cam.eye);
camera.quaternion.setFromRotationMatrix(new THREE.Matrix4().makeBasis(x, y.clone().negate(), z.clone().negate()));
const [near, far] = [0.01, 20.0];
const [fx, fy] = cam.focal;
const [cx, cy] = cam.principal;
camera.projectionMatrix.set(
  (2 * fx) / width, 0, 1 - (2 * cx) / width, 0,
  0, (2 * fy) / height, (2 * cy) / height - 1, 0,
  0, 0, -(far + near) / (far - near), (-2 * far * near) / (far - near),
  0, 0, -1, 0);
camera.projectionMatrixInverse.copy(camera.projectionMatrix).invert();
const controls = new OrbitControls(camera, renderer.domElement);
controls.target.set(0, 0, 0);  // the head's centre
controls.update();

const loader = new GLTFLoader();
loader.register((parser) => new VRMLoaderPlugin(parser));
const gltf = await loader.loadAsync("hair.glb");
scene.add(gltf.scene);
const springs = gltf.userData.vrmSpringBoneManager;
const mtoon = gltf.userData.vrmMToonMaterials || [];
for (const m of mtoon) m.vertexColors = false;  // MToon's lit and shade colours, as VRM apps show them
const head = gltf.scene.getObjectByName("head");
const rest = head.quaternion.clone();
const wind = new THREE.Quaternion();
const clock = new THREE.Clock();

function frame() {
  const dt = Math.min(clock.getDelta(), 1 / 20);
  const t = clock.elapsedTime;
  if (config.wind) {
    // A gentle sway of the head (one to three degrees) that the springs follow.
    wind.setFromEuler(new THREE.Euler(0.02 * Math.sin(2.1 * t), 0.05 * Math.sin(1.3 * t), 0.03 * Math.sin(1.7 * t)));
    head.quaternion.copy(rest).multiply(wind);
  }
  scene.updateMatrixWorld();
  if (springs) springs.update(dt);
  for (const m of mtoon) m.update(dt);
  renderer.render(scene, camera);
  window.diffhair.frames += 1;
  if (window.diffhair.frames === 3) window.diffhair.ready = true;
  requestAnimationFrame(frame);
}
requestAnimationFrame(frame);
