// The parts of three.js (0.188.0, npm) that reconbench's report viewer uses, as one classic script that
// sets window.THREE (a page opened from file:// may not load ES modules).
export {
  WebGLRenderer, Scene, PerspectiveCamera, Mesh, Points, BufferGeometry, BufferAttribute, ShaderMaterial,
  Color, Vector3, Box3, DoubleSide,
} from "three";
export { OrbitControls } from "three/examples/jsm/controls/OrbitControls.js";
export { GLTFLoader } from "three/examples/jsm/loaders/GLTFLoader.js";
