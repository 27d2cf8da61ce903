// skyplan plan viewer: a compact WebGL 1 orbit viewer for the report page (no dependencies).
// Reads the JSON in <script id="plan-data">: mesh (positions, normals, colors, indices as
// base64 little-endian Float32 / Uint32) and line segments (positions, colors), bounds.
(function () {
  "use strict";
  var status = document.getElementById("status");
  function say(text) { status.textContent = text; }
  function bytes(b64) {
    var s = atob(b64), u = new Uint8Array(s.length);
    for (var i = 0; i < s.length; i++) u[i] = s.charCodeAt(i);
    return u.buffer;
  }
  var D = JSON.parse(document.getElementById("plan-data").textContent);
  var canvas = document.getElementById("view");
  var gl = canvas.getContext("webgl", { preserveDrawingBuffer: true, antialias: true });
  if (!gl) { say("WebGL is not available in this browser: the 3D view cannot be drawn."); return; }
  var bigIndex = !!gl.getExtension("OES_element_index_uint");

  var VS = "attribute vec3 p; attribute vec3 c; attribute vec3 n; uniform mat4 m;" +
    "uniform float lit; varying vec3 vc; void main() { gl_Position = m * vec4(p, 1.0);" +
    "float l = 1.0; if (lit > 0.5) { l = 0.35 + 0.65 * abs(dot(normalize(n)," +
    " normalize(vec3(0.4, 0.3, 0.85)))); } vc = c * l; }";
  var FS = "precision mediump float; varying vec3 vc; void main() { gl_FragColor =" +
    " vec4(vc, 1.0); }";
  function shader(type, src) {
    var s = gl.createShader(type);
    gl.shaderSource(s, src);
    gl.compileShader(s);
    if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(s));
    return s;
  }
  var prog = gl.createProgram();
  gl.attachShader(prog, shader(gl.VERTEX_SHADER, VS));
  gl.attachShader(prog, shader(gl.FRAGMENT_SHADER, FS));
  gl.linkProgram(prog);
  if (!gl.getProgramParameter(prog, gl.LINK_STATUS)) throw new Error(gl.getProgramInfoLog(prog));
  gl.useProgram(prog);
  var loc = { p: gl.getAttribLocation(prog, "p"), c: gl.getAttribLocation(prog, "c"),
              n: gl.getAttribLocation(prog, "n"), m: gl.getUniformLocation(prog, "m"),
              lit: gl.getUniformLocation(prog, "lit") };
  function buffer(data, target) {
    var b = gl.createBuffer();
    gl.bindBuffer(target || gl.ARRAY_BUFFER, b);
    gl.bufferData(target || gl.ARRAY_BUFFER, data, gl.STATIC_DRAW);
    return b;
  }
  var layers = [];
  if (D.mesh) {
    var idx = new Uint32Array(bytes(D.mesh.indices));
    if (!bigIndex) idx = new Uint16Array(idx);
    layers.push({ name: "mesh", mode: gl.TRIANGLES, lit: 1, count: idx.length,
                  p: buffer(new Float32Array(bytes(D.mesh.positions))),
                  c: buffer(new Float32Array(bytes(D.mesh.colors))),
                  n: buffer(new Float32Array(bytes(D.mesh.normals))),
                  i: buffer(idx, gl.ELEMENT_ARRAY_BUFFER), type: bigIndex ? gl.UNSIGNED_INT :
                  gl.UNSIGNED_SHORT, on: true });
  }
  D.lines.forEach(function (L) {
    var pos = new Float32Array(bytes(L.positions));
    layers.push({ name: L.name, mode: gl.LINES, lit: 0, count: pos.length / 3,
                  p: buffer(pos), c: buffer(new Float32Array(bytes(L.colors))), n: null,
                  on: true });
  });

  var lo = D.bounds[0], hi = D.bounds[1];
  var centre = [0, 1, 2].map(function (k) { return 0.5 * (lo[k] + hi[k]); });
  var radius = Math.max(1e-3, 0.5 * Math.hypot(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]));
  var view = { yaw: -0.6, pitch: 0.55, dist: 1.9 * radius };

  function mul(a, b) {
    var o = new Float32Array(16);
    for (var i = 0; i < 4; i++) for (var j = 0; j < 4; j++) {
      var s = 0;
      for (var k = 0; k < 4; k++) s += a[k * 4 + j] * b[i * 4 + k];
      o[i * 4 + j] = s;
    }
    return o;
  }
  function perspective(fovy, aspect, near, far) {
    var f = 1 / Math.tan(fovy / 2), nf = 1 / (near - far);
    return new Float32Array([f / aspect, 0, 0, 0, 0, f, 0, 0, 0, 0, (far + near) * nf, -1,
                             0, 0, 2 * far * near * nf, 0]);
  }
  function lookAt(eye, at, up) {
    var z = [eye[0] - at[0], eye[1] - at[1], eye[2] - at[2]];
    var zl = Math.hypot(z[0], z[1], z[2]); z = z.map(function (v) { return v / zl; });
    var x = [up[1] * z[2] - up[2] * z[1], up[2] * z[0] - up[0] * z[2], up[0] * z[1] - up[1] * z[0]];
    var xl = Math.hypot(x[0], x[1], x[2]) || 1; x = x.map(function (v) { return v / xl; });
    var y = [z[1] * x[2] - z[2] * x[1], z[2] * x[0] - z[0] * x[2], z[0] * x[1] - z[1] * x[0]];
    function d(a) { return -(a[0] * eye[0] + a[1] * eye[1] + a[2] * eye[2]); }
    return new Float32Array([x[0], y[0], z[0], 0, x[1], y[1], z[1], 0, x[2], y[2], z[2], 0,
                             d(x), d(y), d(z), 1]);
  }
  function draw() {
    var w = canvas.width, h = canvas.height;
    gl.viewport(0, 0, w, h);
    gl.clearColor(0.97, 0.97, 0.98, 1);
    gl.enable(gl.DEPTH_TEST);
    gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
    var cp = Math.cos(view.pitch);
    var eye = [centre[0] + view.dist * cp * Math.cos(view.yaw),
               centre[1] + view.dist * cp * Math.sin(view.yaw),
               centre[2] + view.dist * Math.sin(view.pitch)];
    var m = mul(perspective(0.8, w / h, view.dist / 500, view.dist * 10),
                lookAt(eye, centre, [0, 0, 1]));
    gl.uniformMatrix4fv(loc.m, false, m);
    var tris = 0, segs = 0;
    layers.forEach(function (L) {
      if (!L.on) return;
      gl.uniform1f(loc.lit, L.lit);
      gl.bindBuffer(gl.ARRAY_BUFFER, L.p);
      gl.enableVertexAttribArray(loc.p);
      gl.vertexAttribPointer(loc.p, 3, gl.FLOAT, false, 0, 0);
      gl.bindBuffer(gl.ARRAY_BUFFER, L.c);
      gl.enableVertexAttribArray(loc.c);
      gl.vertexAttribPointer(loc.c, 3, gl.FLOAT, false, 0, 0);
      if (L.n) {
        gl.bindBuffer(gl.ARRAY_BUFFER, L.n);
        gl.enableVertexAttribArray(loc.n);
        gl.vertexAttribPointer(loc.n, 3, gl.FLOAT, false, 0, 0);
      } else {
        gl.disableVertexAttribArray(loc.n);
        gl.vertexAttrib3f(loc.n, 0, 0, 1);
      }
      if (L.mode === gl.TRIANGLES) {
        gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, L.i);
        gl.drawElements(gl.TRIANGLES, L.count, L.type, 0);
        tris += L.count / 3;
      } else {
        gl.drawArrays(gl.LINES, 0, L.count);
        segs += L.count / 2;
      }
    });
    say("drawn: " + tris + " triangles, " + segs + " line segments (drag to turn, wheel to zoom)");
  }
  var drag = null;
  canvas.addEventListener("mousedown", function (e) { drag = [e.clientX, e.clientY]; });
  window.addEventListener("mouseup", function () { drag = null; });
  window.addEventListener("mousemove", function (e) {
    if (!drag) return;
    view.yaw -= 0.008 * (e.clientX - drag[0]);
    view.pitch = Math.max(-1.5, Math.min(1.5, view.pitch + 0.008 * (e.clientY - drag[1])));
    drag = [e.clientX, e.clientY];
    draw();
  });
  canvas.addEventListener("wheel", function (e) {
    e.preventDefault();
    view.dist *= Math.exp(0.001 * e.deltaY);
    draw();
  }, { passive: false });
  document.querySelectorAll("input[data-layer]").forEach(function (box) {
    box.addEventListener("change", function () {
      layers.forEach(function (L) { if (L.name === box.dataset.layer) L.on = box.checked; });
      draw();
    });
  });
  draw();
})();
