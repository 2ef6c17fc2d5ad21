// reconbench report: the interactive 3D view of each scene (reports/viewer.py writes the data).
// Each <div class="rb-view" data-scene data-src> gets one canvas: per method a pair of panels,
// the method's mesh coloured by accuracy and the GT coloured by completeness against it, all
// drawn through one camera (orbit: left drag, pan: right drag, zoom: wheel). The scene's data
// is a script (plots/<scene>/view.js calling reconbenchScene), loaded when the view comes near
// the screen, so the page works from file:// and served alike.
(function () {
  "use strict";
  var AMBIENT = 0.45, DIFFUSE = 0.55;  // shade = AMBIENT + DIFFUSE |n . light|, as reports/render.py
  var LIGHT = [0.3, 1.0, -0.2];  // reports/render.py's LIGHT_DIR in three's camera axes (y up, z back)
  var CEILING_CUT = 0.75;  // the overview keeps what lies below this share of the GT's height (reports/pictures.py)
  var LABEL_PX = 38, MIN_PANEL_PX = 300, ASPECT = 0.75, POINT_PX = 2.0;
  var pending = {};  // scene -> the view waiting for its data script
  var shared = null;  // one WebGL renderer draws every view and each copies its picture: a browser
                      // keeps only about 16 WebGL contexts a page, a benchmark has more scenes
  window.reconbenchViews = {};  // scene -> state, read by tests/test_viewer.py

  window.reconbenchScene = function (doc) {
    var view = pending[doc.scene];
    if (view) { delete pending[doc.scene]; view.build(doc); }
  };

  var VERTEX = [
    "attribute vec3 rgb;", "uniform vec3 uUp;", "uniform float uPointPx;",
    "varying vec3 vColor;", "varying vec3 vView;", "varying float vHeight;",
    "void main() {",
    "  vec4 world = modelMatrix * vec4(position, 1.0);",
    "  vec4 mv = viewMatrix * world;",
    "  vHeight = dot(world.xyz, uUp); vView = mv.xyz; vColor = rgb;",
    "  gl_PointSize = uPointPx;",
    "  gl_Position = projectionMatrix * mv;",
    "}"].join("\n");
  var FRAGMENT = [
    "uniform float uCut;", "uniform vec3 uLight;", "uniform float uShaded;",
    "varying vec3 vColor;", "varying vec3 vView;", "varying float vHeight;",
    "void main() {",
    "  if (vHeight > uCut) discard;",
    "  float shade = 1.0;",
    "  if (uShaded > 0.5) {",
    "    vec3 n = normalize(cross(dFdx(vView), dFdy(vView)));",
    "    shade = " + AMBIENT.toFixed(3) + " + " + DIFFUSE.toFixed(3) + " * abs(dot(n, uLight));",
    "  }",
    "  gl_FragColor = vec4(vColor * shade, 1.0);",
    "}"].join("\n");

  function fmt(v) { return v === null || v === undefined ? "-" : v.toFixed(3); }

  function bytesOf(b64) {
    var s = atob(b64), out = new Uint8Array(s.length);
    for (var i = 0; i < s.length; i++) out[i] = s.charCodeAt(i);
    return out;
  }

  // base64 of a gzipped .glb -> the THREE object of its one node (Mesh or Points)
  function loadShape(b64) {
    var stream = new Blob([bytesOf(b64)]).stream().pipeThrough(new DecompressionStream("gzip"));
    return new Response(stream).arrayBuffer().then(function (buffer) {
      return new THREE.GLTFLoader().parseAsync(buffer, "");
    }).then(function (gltf) {
      var node = null;
      gltf.scene.traverse(function (o) { if (!node && (o.isMesh || o.isPoints)) node = o; });
      if (!node) throw new Error("reconbench viewer: a shape without a mesh");
      return node;
    });
  }

  // a geometry sharing `node`'s positions and triangles, its vertices coloured by `levels`
  function colouredGeometry(node, levels, lut) {
    var src = node.geometry, n = src.attributes.position.count, rgb = new Uint8Array(3 * n);
    for (var i = 0; i < n; i++) {
      var k = Math.round(levels.getX(i) * 255) * 3;
      rgb[3 * i] = lut[k]; rgb[3 * i + 1] = lut[k + 1]; rgb[3 * i + 2] = lut[k + 2];
    }
    var g = new THREE.BufferGeometry();
    g.setAttribute("position", src.attributes.position);
    if (src.index) g.setIndex(src.index);
    g.setAttribute("rgb", new THREE.BufferAttribute(rgb, 3, true));
    return g;
  }

  function View(el) {
    this.el = el;
    this.scene = el.getAttribute("data-scene");
    this.state = {ready: false, error: null, draws: 0, panels: [], keyFrames: []};
    window.reconbenchViews[this.scene] = this.state;
  }

  View.prototype.load = function () {
    var self = this, script = document.createElement("script");
    pending[this.scene] = this;
    this.el.textContent = "loading the 3D view ...";
    script.src = this.el.getAttribute("data-src");
    script.onerror = function () { self.fail("cannot read " + script.src); };
    document.head.appendChild(script);
  };

  View.prototype.fail = function (why) {
    this.state.error = String(why);
    this.el.textContent = "3D view unavailable: " + why;
    console.error("reconbench viewer:", why);
  };

  View.prototype.build = function (doc) {
    var self = this, lut = new Uint8Array(doc.colour_map.match(/../g).map(function (h) { return parseInt(h, 16); }));
    this.doc = doc;
    var shapes = [loadShape(doc.gt.glb)].concat(doc.methods.map(function (m) { return loadShape(m.glb); }));
    Promise.all(shapes).then(function (nodes) { self.assemble(nodes, lut); })
      .catch(function (e) { self.fail(e && e.message ? e.message : e); });
  };

  View.prototype.material = function (shaded) {
    var m = new THREE.ShaderMaterial({vertexShader: VERTEX, fragmentShader: FRAGMENT, side: THREE.DoubleSide,
      uniforms: {uUp: {value: this.up}, uCut: {value: 1e9}, uLight: {value: new THREE.Vector3().fromArray(LIGHT).normalize()},
                 uShaded: {value: shaded ? 1.0 : 0.0}, uPointPx: {value: POINT_PX * window.devicePixelRatio}}});
    this.materials.push(m);
    return m;
  };

  View.prototype.object = function (node, geometry, points) {
    var o = points ? new THREE.Points(geometry, this.material(false)) : new THREE.Mesh(geometry, this.material(true));
    o.position.copy(node.position); o.quaternion.copy(node.quaternion); o.scale.copy(node.scale);
    var s = new THREE.Scene();
    s.add(o);
    return s;
  };

  View.prototype.assemble = function (nodes, lut) {
    var doc = this.doc, gt = nodes[0], self = this;
    this.up = new THREE.Vector3().fromArray(doc.up);
    this.materials = [];
    this.panels = [];
    doc.methods.forEach(function (m, i) {
      var node = nodes[i + 1], points = m.kind === "points";
      self.panels.push({scene: self.object(node, colouredGeometry(node, node.geometry.attributes._error_0, lut), points),
                        title: m.label + ": accuracy" + (points ? " (points)" : ""),
                        scores: "F " + fmt(m.fscore) + " · P " + fmt(m.prec) + " · R " + fmt(m.recall)});
      self.panels.push({scene: self.object(gt, colouredGeometry(gt, gt.geometry.attributes["_error_" + i], lut), false),
                        title: "GT: completeness against " + m.label, scores: "recall " + fmt(m.recall)});
    });
    gt.geometry.computeBoundingBox();
    gt.updateMatrixWorld(true);
    this.box = gt.geometry.boundingBox.clone().applyMatrix4(gt.matrixWorld);
    this.heights = [this.box.min.dot(this.up), this.box.max.dot(this.up)];
    if (this.heights[0] > this.heights[1]) this.heights.reverse();
    this.dom(lut);
    this.camera = new THREE.PerspectiveCamera(60, 1 / ASPECT, 0.02, 500);
    this.camera.up.copy(this.up);
    if (!shared) {
      shared = new THREE.WebGLRenderer({antialias: true});
      shared.setClearColor(0xffffff, 1);
    }
    this.controls = new THREE.OrbitControls(this.camera, this.canvas);
    this.controls.addEventListener("change", function () { self.draw(); });
    window.addEventListener("resize", function () { self.layout(); self.draw(); });
    this.layout();
    this.overview();
    // where each panel is on the screen now (tests/test_viewer.py reads it)
    this.state.panelRects = function () {
      var rect = self.canvas.getBoundingClientRect(), s = self.size;
      return self.panels.map(function (p) {
        return {title: p.title, x: rect.left + p.x, y: rect.top + p.y, w: s.w, h: s.h};
      });
    };
    this.state.ready = true;
  };

  View.prototype.dom = function (lut) {
    var self = this, doc = this.doc, el = this.el;
    el.textContent = "";
    var bar = document.createElement("div");
    bar.className = "rb-bar";
    var buttons = [["overview", function () { self.overview(); }]].concat(doc.key_frames.map(function (k, i) {
      return ["frame " + k.frame_id, function () { self.keyFrame(i); }];
    }));
    buttons.forEach(function (b) {
      var button = document.createElement("button");
      button.type = "button"; button.textContent = b[0];
      button.addEventListener("click", b[1]);
      bar.appendChild(button);
    });
    var cut = document.createElement("label");
    cut.className = "rb-cut";
    cut.textContent = "cut above ";
    this.slider = document.createElement("input");
    this.slider.type = "range"; this.slider.min = 0; this.slider.max = 100; this.slider.value = 100;
    this.slider.addEventListener("input", function () { self.setCut(self.slider.value / 100); });
    cut.appendChild(this.slider);
    bar.appendChild(cut);
    bar.appendChild(this.legend(lut));
    el.appendChild(bar);
    this.stage = document.createElement("div");
    this.stage.className = "rb-stage";
    this.canvas = document.createElement("canvas");
    this.stage.appendChild(this.canvas);
    this.labels = this.panels.map(function (p) {
      var d = document.createElement("div");
      d.className = "rb-label";
      d.innerHTML = "<b></b><span></span>";
      d.firstChild.textContent = p.title; d.lastChild.textContent = p.scores;
      self.stage.appendChild(d);
      return d;
    });
    el.appendChild(this.stage);
    this.state.keyFrames = doc.key_frames.map(function (k) { return k.frame_id; });
  };

  // the colour bar of the static pictures: 0 .. clip in cm, the F-score threshold marked
  View.prototype.legend = function (lut) {
    var doc = this.doc, stops = [];
    for (var i = 0; i <= 16; i++) {
      var k = Math.min(255, Math.round(i * 16)) * 3;
      stops.push("rgb(" + lut[k] + "," + lut[k + 1] + "," + lut[k + 2] + ") " + (i * 100 / 16) + "%");
    }
    var box = document.createElement("span");
    box.className = "rb-legend";
    box.innerHTML = "<span>0</span><span class=\"rb-ramp\"><i></i></span><span></span><span></span>";
    box.children[1].style.background = "linear-gradient(to right," + stops.join(",") + ")";
    box.children[1].firstChild.style.left = (100 * doc.threshold_m / doc.clip_m) + "%";
    box.children[2].textContent = (100 * doc.clip_m).toFixed(0) + " cm";
    box.children[3].textContent = "distance; black mark: the F-score threshold, " + (100 * doc.threshold_m).toFixed(0) + " cm";
    return box;
  };

  View.prototype.layout = function () {
    var width = this.el.clientWidth || 960, pairs = Math.max(1, Math.floor(width / (2 * MIN_PANEL_PX)));
    pairs = Math.min(pairs, this.doc.methods.length);
    var cols = 2 * pairs, w = Math.floor(width / cols), h = Math.round(w * ASPECT);
    var rows = Math.ceil(this.panels.length / cols), self = this;
    this.size = {w: w, h: h, height: rows * (h + LABEL_PX)};
    this.stage.style.height = this.size.height + "px";
    this.size.width = cols * w;
    var dpr = window.devicePixelRatio || 1;
    this.canvas.width = Math.round(this.size.width * dpr);
    this.canvas.height = Math.round(this.size.height * dpr);
    this.canvas.style.width = this.size.width + "px";
    this.canvas.style.height = this.size.height + "px";
    this.panels.forEach(function (p, i) {
      p.x = (i % cols) * w; p.y = Math.floor(i / cols) * (h + LABEL_PX) + LABEL_PX;
      var label = self.labels[i];
      label.style.left = p.x + "px"; label.style.top = (p.y - LABEL_PX) + "px"; label.style.width = w + "px";
    });
    this.camera.aspect = w / h;
    this.camera.updateProjectionMatrix();
  };

  View.prototype.draw = function () {
    var r = shared, H = this.size.height, s = this.size, self = this;
    r.setPixelRatio(window.devicePixelRatio || 1);
    r.setSize(s.width, H, false);
    r.setScissorTest(false);
    r.clear();
    r.setScissorTest(true);
    this.panels.forEach(function (p) {
      r.setViewport(p.x, H - p.y - s.h, s.w, s.h);
      r.setScissor(p.x, H - p.y - s.h, s.w, s.h);
      r.render(p.scene, self.camera);
    });
    var ctx = this.canvas.getContext("2d");  // in the same task as the render: the picture is still there
    ctx.clearRect(0, 0, this.canvas.width, this.canvas.height);
    ctx.drawImage(r.domElement, 0, 0, this.canvas.width, this.canvas.height);
    this.state.draws += 1;
    this.state.camera = {position: this.camera.position.toArray(), target: this.controls.target.toArray()};
  };

  View.prototype.setCut = function (share) {
    var cut = share >= 1 ? 1e9 : this.heights[0] + share * (this.heights[1] - this.heights[0]);
    this.materials.forEach(function (m) { m.uniforms.uCut.value = cut; });
    this.slider.value = Math.round(100 * Math.min(share, 1));
    this.draw();
  };

  // from above the room, a little to one side (straight down would leave orbiting no 'up')
  View.prototype.overview = function () {
    var centre = this.box.getCenter(new THREE.Vector3()), size = this.box.getSize(new THREE.Vector3());
    var side = Math.abs(this.up.x) > 0.5 ? new THREE.Vector3(0, 1, 0) : new THREE.Vector3(1, 0, 0);
    var reach = 0.4 * size.length() / Math.tan(this.camera.fov * Math.PI / 360);  // the box about fills the panel
    this.camera.position.copy(centre).addScaledVector(this.up, reach).addScaledVector(side, -0.45 * reach);
    this.controls.target.copy(centre);
    this.setCut(CEILING_CUT);
    this.controls.update();
  };

  // the view through a GT key frame: its eye, looking along its axis, its field of view
  View.prototype.keyFrame = function (i) {
    var k = this.doc.key_frames[i], eye = new THREE.Vector3().fromArray(k.eye);
    var forward = new THREE.Vector3().fromArray(k.forward).normalize();
    var centre = this.box.getCenter(new THREE.Vector3());
    var depth = Math.max(0.5, centre.clone().sub(eye).dot(forward));
    this.camera.fov = k.fov_y_deg;
    this.camera.updateProjectionMatrix();
    this.camera.position.copy(eye);
    this.controls.target.copy(eye).addScaledVector(forward, depth);
    this.setCut(1);
    this.controls.update();
  };

  function start() {
    var views = Array.from(document.querySelectorAll(".rb-view")).map(function (el) { return new View(el); });
    if (!window.THREE || !window.DecompressionStream) {
      views.forEach(function (v) { v.fail("this browser lacks WebGL support libraries (three.js or DecompressionStream)"); });
      return;
    }
    var seen = new IntersectionObserver(function (entries) {
      entries.forEach(function (e) {
        if (!e.isIntersecting) return;
        seen.unobserve(e.target);
        views.filter(function (v) { return v.el === e.target; }).forEach(function (v) { v.load(); });
      });
    }, {rootMargin: "400px"});
    views.forEach(function (v) { seen.observe(v.el); });
  }

  if (document.readyState === "loading") document.addEventListener("DOMContentLoaded", start);
  else start();
})();
