// wbr trajectory viewer: plain WebGL 1 (a 2-D canvas painter's fallback when WebGL is missing).
// Self-contained: reads the JSON in <script id="wbr-data">, fetches nothing.
(function () {
  "use strict";
  var body = document.body;
  function fail(msg) {
    body.setAttribute("data-error", String(msg));
    var el = document.getElementById("status");
    if (el) el.textContent = "error: " + msg;
  }
  window.addEventListener("error", function (e) { fail(e.message); });

  var D = JSON.parse(document.getElementById("wbr-data").textContent);

  function b64(s) {
    var bin = atob(s), n = bin.length, out = new Uint8Array(n);
    for (var i = 0; i < n; i++) out[i] = bin.charCodeAt(i);
    return out.buffer;
  }
  var T = D.frames, NJ = D.num_joints;
  var poses = new Float32Array(b64(D.poses));        // (T, NJ, 12): R row-major, then t
  var skel = D.skeleton ? new Float32Array(b64(D.skeleton)) : null;  // (T, 18, 3)
  var NK = D.skeleton ? D.skeleton_joints : 0;

  // ---- tiny matrix helpers (column-major, like WebGL) ----
  function perspective(fovy, aspect, near, far) {
    var f = 1 / Math.tan(fovy / 2), nf = 1 / (near - far);
    return [f / aspect, 0, 0, 0, 0, f, 0, 0, 0, 0, (far + near) * nf, -1, 0, 0, 2 * far * near * nf, 0];
  }
  function lookAt(e, c, up) {
    var z = norm([e[0] - c[0], e[1] - c[1], e[2] - c[2]]);
    var x = norm(cross(up, z)), y = cross(z, x);
    return [x[0], y[0], z[0], 0, x[1], y[1], z[1], 0, x[2], y[2], z[2], 0,
      -dot(x, e), -dot(y, e), -dot(z, e), 1];
  }
  function mul(a, b) {
    var o = new Array(16);
    for (var i = 0; i < 4; i++) for (var j = 0; j < 4; j++) {
      var s = 0;
      for (var k = 0; k < 4; k++) s += a[k * 4 + j] * b[i * 4 + k];
      o[i * 4 + j] = s;
    }
    return o;
  }
  function cross(a, b) { return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]; }
  function dot(a, b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
  function norm(a) { var n = Math.sqrt(dot(a, a)) || 1; return [a[0] / n, a[1] / n, a[2] / n]; }
  function modelMatrix(t, j) {
    var o = (t * NJ + j) * 12, p = poses;
    return [p[o], p[o + 3], p[o + 6], 0, p[o + 1], p[o + 4], p[o + 7], 0, p[o + 2], p[o + 5], p[o + 8], 0,
      p[o + 9], p[o + 10], p[o + 11], 1];
  }

  // ---- meshes: expand to flat-shaded triangle soup (positions + face normals) ----
  var meshes = D.meshes.map(function (m) {
    var v = new Float32Array(b64(m.v)), ix = new Uint32Array(b64(m.i));
    var n = ix.length, pos = new Float32Array(n * 3), nrm = new Float32Array(n * 3);
    for (var f = 0; f < n; f += 3) {
      var a = ix[f] * 3, b = ix[f + 1] * 3, c = ix[f + 2] * 3;
      var u = [v[b] - v[a], v[b + 1] - v[a + 1], v[b + 2] - v[a + 2]];
      var w = [v[c] - v[a], v[c + 1] - v[a + 1], v[c + 2] - v[a + 2]];
      var nn = norm(cross(u, w));
      for (var k = 0; k < 3; k++) {
        var src = ix[f + k] * 3, dst = (f + k) * 3;
        pos[dst] = v[src]; pos[dst + 1] = v[src + 1]; pos[dst + 2] = v[src + 2];
        nrm[dst] = nn[0]; nrm[dst + 1] = nn[1]; nrm[dst + 2] = nn[2];
      }
    }
    return { joint: m.joint, color: m.color, pos: pos, nrm: nrm, count: n };
  });

  // ---- camera ----
  var canvas = document.getElementById("view");
  var cam = { az: D.camera.azimuth, el: D.camera.elevation, dist: D.camera.distance };
  function target(t) {
    var o = (t * NJ + D.root_joint) * 12;
    return [poses[o + 9], poses[o + 10], D.camera.target_z];
  }
  function viewProj(t) {
    var c = target(t);
    var e = [c[0] + cam.dist * Math.cos(cam.el) * Math.cos(cam.az),
      c[1] + cam.dist * Math.cos(cam.el) * Math.sin(cam.az),
      c[2] + cam.dist * Math.sin(cam.el)];
    var P = perspective(0.8, canvas.width / canvas.height, 0.05, 100.0);
    return mul(P, lookAt(e, c, [0, 0, 1]));
  }

  var gl = null;
  if (!D.force_2d) try {
    gl = canvas.getContext("webgl", { preserveDrawingBuffer: true, antialias: true }) ||
      canvas.getContext("experimental-webgl", { preserveDrawingBuffer: true });
  } catch (e) { gl = null; }
  var draw = gl ? makeWebGL(gl) : make2D(canvas.getContext("2d"));
  body.setAttribute("data-renderer", gl ? "webgl" : "canvas2d");

  function makeWebGL(gl) {
    function shader(type, src) {
      var s = gl.createShader(type);
      gl.shaderSource(s, src); gl.compileShader(s);
      if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(s));
      return s;
    }
    function program(vs, fs) {
      var p = gl.createProgram();
      gl.attachShader(p, shader(gl.VERTEX_SHADER, vs)); gl.attachShader(p, shader(gl.FRAGMENT_SHADER, fs));
      gl.linkProgram(p);
      if (!gl.getProgramParameter(p, gl.LINK_STATUS)) throw new Error(gl.getProgramInfoLog(p));
      return p;
    }
    var mesh = program(
      "attribute vec3 p; attribute vec3 n; uniform mat4 M, VP; varying vec3 vn;" +
      "void main(){ vn = (M * vec4(n, 0.0)).xyz; gl_Position = VP * M * vec4(p, 1.0); }",
      "precision mediump float; varying vec3 vn; uniform vec3 col;" +
      "void main(){ vec3 N = normalize(vn); float l = 0.35 + 0.55 * abs(dot(N, normalize(vec3(0.4, 0.3, 0.85))))" +
      " + 0.2 * abs(dot(N, normalize(vec3(-0.6, -0.5, 0.2)))); gl_FragColor = vec4(col * l, 1.0); }");
    var flat = program(
      "attribute vec3 p; uniform mat4 VP; uniform float ps; void main(){ gl_Position = VP * vec4(p, 1.0); gl_PointSize = ps; }",
      "precision mediump float; uniform vec3 col; void main(){ gl_FragColor = vec4(col, 1.0); }");
    var loc = {
      p: gl.getAttribLocation(mesh, "p"), n: gl.getAttribLocation(mesh, "n"), M: gl.getUniformLocation(mesh, "M"),
      VP: gl.getUniformLocation(mesh, "VP"), col: gl.getUniformLocation(mesh, "col"),
      fp: gl.getAttribLocation(flat, "p"), fVP: gl.getUniformLocation(flat, "VP"),
      fcol: gl.getUniformLocation(flat, "col"), fps: gl.getUniformLocation(flat, "ps")
    };
    meshes.forEach(function (m) {
      m.bp = gl.createBuffer(); gl.bindBuffer(gl.ARRAY_BUFFER, m.bp); gl.bufferData(gl.ARRAY_BUFFER, m.pos, gl.STATIC_DRAW);
      m.bn = gl.createBuffer(); gl.bindBuffer(gl.ARRAY_BUFFER, m.bn); gl.bufferData(gl.ARRAY_BUFFER, m.nrm, gl.STATIC_DRAW);
    });
    // ground grid, 0.5 m spacing
    var g = [], R = 6;
    for (var i = -R; i <= R; i += 0.5) { g.push(i, -R, 0, i, R, 0, -R, i, 0, R, i, 0); }
    var grid = gl.createBuffer(); gl.bindBuffer(gl.ARRAY_BUFFER, grid); gl.bufferData(gl.ARRAY_BUFFER, new Float32Array(g), gl.STATIC_DRAW);
    var gridCount = g.length / 3;
    var bones = gl.createBuffer(), joints = gl.createBuffer();
    gl.enable(gl.DEPTH_TEST);
    return function (t) {
      gl.viewport(0, 0, canvas.width, canvas.height);
      gl.clearColor(0.93, 0.95, 0.97, 1); gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
      var VP = viewProj(t), ntri = 0;
      gl.useProgram(flat); gl.uniformMatrix4fv(loc.fVP, false, VP); gl.uniform1f(loc.fps, 6.0);
      gl.enableVertexAttribArray(loc.fp);
      gl.uniform3fv(loc.fcol, [0.72, 0.75, 0.8]);
      gl.bindBuffer(gl.ARRAY_BUFFER, grid); gl.vertexAttribPointer(loc.fp, 3, gl.FLOAT, false, 0, 0);
      gl.drawArrays(gl.LINES, 0, gridCount);
      if (skel) {
        var seg = [], pts = [];
        D.bones.forEach(function (b) {
          for (var k = 0; k < 2; k++) { var o = (t * NK + b[k]) * 3; seg.push(skel[o], skel[o + 1], skel[o + 2]); }
        });
        for (var j = 0; j < NK; j++) { var o = (t * NK + j) * 3; pts.push(skel[o], skel[o + 1], skel[o + 2]); }
        gl.uniform3fv(loc.fcol, [0.85, 0.35, 0.1]);
        gl.bindBuffer(gl.ARRAY_BUFFER, bones); gl.bufferData(gl.ARRAY_BUFFER, new Float32Array(seg), gl.DYNAMIC_DRAW);
        gl.vertexAttribPointer(loc.fp, 3, gl.FLOAT, false, 0, 0); gl.drawArrays(gl.LINES, 0, seg.length / 3);
        gl.bindBuffer(gl.ARRAY_BUFFER, joints); gl.bufferData(gl.ARRAY_BUFFER, new Float32Array(pts), gl.DYNAMIC_DRAW);
        gl.vertexAttribPointer(loc.fp, 3, gl.FLOAT, false, 0, 0); gl.drawArrays(gl.POINTS, 0, NK);
      }
      gl.disableVertexAttribArray(loc.fp);
      gl.useProgram(mesh); gl.uniformMatrix4fv(loc.VP, false, VP);
      gl.enableVertexAttribArray(loc.p); gl.enableVertexAttribArray(loc.n);
      meshes.forEach(function (m) {
        gl.uniformMatrix4fv(loc.M, false, modelMatrix(t, m.joint)); gl.uniform3fv(loc.col, m.color);
        gl.bindBuffer(gl.ARRAY_BUFFER, m.bp); gl.vertexAttribPointer(loc.p, 3, gl.FLOAT, false, 0, 0);
        gl.bindBuffer(gl.ARRAY_BUFFER, m.bn); gl.vertexAttribPointer(loc.n, 3, gl.FLOAT, false, 0, 0);
        gl.drawArrays(gl.TRIANGLES, 0, m.count); ntri += m.count / 3;
      });
      gl.disableVertexAttribArray(loc.p); gl.disableVertexAttribArray(loc.n);
      return ntri;
    };
  }

  function make2D(ctx) {
    // Painter's algorithm over projected triangles: slow but needs nothing but a 2-D canvas.
    return function (t) {
      var W = canvas.width, H = canvas.height, VP = viewProj(t), faces = [];
      ctx.fillStyle = "#eef2f7"; ctx.fillRect(0, 0, W, H);
      function proj(M, x, y, z) {
        var X = M[0] * x + M[4] * y + M[8] * z + M[12], Y = M[1] * x + M[5] * y + M[9] * z + M[13];
        var Wc = M[3] * x + M[7] * y + M[11] * z + M[15], Z = M[2] * x + M[6] * y + M[10] * z + M[14];
        return [(X / Wc * 0.5 + 0.5) * W, (0.5 - Y / Wc * 0.5) * H, Z / Wc, Wc];
      }
      ctx.strokeStyle = "#b8bfcc"; ctx.lineWidth = 1;
      for (var g = -6; g <= 6; g += 0.5) {
        for (var s = -6; s < 6; s += 0.5) {  // short segments, so those behind the camera can be skipped
          [[g, s, g, s + 0.5], [s, g, s + 0.5, g]].forEach(function (L) {
            var p1 = proj(VP, L[0], L[1], 0), p2 = proj(VP, L[2], L[3], 0);
            if (p1[3] > 0.05 && p2[3] > 0.05) { ctx.beginPath(); ctx.moveTo(p1[0], p1[1]); ctx.lineTo(p2[0], p2[1]); ctx.stroke(); }
          });
        }
      }
      meshes.forEach(function (m) {
        var MVP = mul(VP, modelMatrix(t, m.joint)), Mm = modelMatrix(t, m.joint);
        for (var f = 0; f < m.count; f += 3) {
          var a = proj(MVP, m.pos[f * 3], m.pos[f * 3 + 1], m.pos[f * 3 + 2]);
          var b = proj(MVP, m.pos[f * 3 + 3], m.pos[f * 3 + 4], m.pos[f * 3 + 5]);
          var c = proj(MVP, m.pos[f * 3 + 6], m.pos[f * 3 + 7], m.pos[f * 3 + 8]);
          var n = [m.nrm[f * 3], m.nrm[f * 3 + 1], m.nrm[f * 3 + 2]];
          var wn = norm([Mm[0] * n[0] + Mm[4] * n[1] + Mm[8] * n[2], Mm[1] * n[0] + Mm[5] * n[1] + Mm[9] * n[2],
            Mm[2] * n[0] + Mm[6] * n[1] + Mm[10] * n[2]]);
          var l = 0.35 + 0.55 * Math.abs(dot(wn, norm([0.4, 0.3, 0.85])));
          faces.push([(a[2] + b[2] + c[2]) / 3, a, b, c, m.color, l]);
        }
      });
      faces.sort(function (p, q) { return q[0] - p[0]; });
      faces.forEach(function (F) {
        var c = F[4], l = F[5];
        ctx.fillStyle = "rgb(" + Math.round(255 * c[0] * l) + "," + Math.round(255 * c[1] * l) + "," + Math.round(255 * c[2] * l) + ")";
        ctx.beginPath(); ctx.moveTo(F[1][0], F[1][1]); ctx.lineTo(F[2][0], F[2][1]); ctx.lineTo(F[3][0], F[3][1]);
        ctx.closePath(); ctx.fill();
      });
      if (skel) {
        ctx.strokeStyle = "#d9591a"; ctx.lineWidth = 3;
        D.bones.forEach(function (bn) {
          var o1 = (t * NK + bn[0]) * 3, o2 = (t * NK + bn[1]) * 3;
          var p1 = proj(VP, skel[o1], skel[o1 + 1], skel[o1 + 2]), p2 = proj(VP, skel[o2], skel[o2 + 1], skel[o2 + 2]);
          ctx.beginPath(); ctx.moveTo(p1[0], p1[1]); ctx.lineTo(p2[0], p2[1]); ctx.stroke();
        });
      }
      return faces.length;
    };
  }

  // ---- UI: play/pause, time slider, speed, orbit with the mouse ----
  var slider = document.getElementById("time"), button = document.getElementById("play");
  var label = document.getElementById("clock"), speed = document.getElementById("speed");
  slider.max = String(T - 1);
  var frame = 0, playing = true, last = null, acc = 0, drawn = 0;
  function render() {
    var n = draw(frame);
    drawn += 1;
    body.setAttribute("data-frames-drawn", String(drawn));
    body.setAttribute("data-triangles", String(n));
    slider.value = String(frame);
    label.textContent = (frame / D.fps).toFixed(2) + " s / " + ((T - 1) / D.fps).toFixed(2) + " s  (frame " + frame + ")" + dynamicsText(frame);
  }
  // The dynamics check's residual at the checked frame nearest below this one (it strides to ~30 fps).
  function dynamicsText(f) {
    var dyn = D.dynamics;
    if (!dyn || !dyn.frames.length || f < dyn.frames[0] || f > dyn.frames[dyn.frames.length - 1]) { return ""; }
    var lo = 0, hi = dyn.frames.length - 1;
    while (lo < hi) { var mid = (lo + hi + 1) >> 1; if (dyn.frames[mid] <= f) { lo = mid; } else { hi = mid - 1; } }
    var r = dyn.residual[lo];
    return "  residual " + r.toFixed(2) + (r <= dyn.threshold ? " (consistent)" : " (not consistent)");
  }
  function tick(now) {
    if (playing && last !== null) {
      acc += (now - last) / 1000 * D.fps * parseFloat(speed.value);
      var step = Math.floor(acc);
      if (step > 0) { acc -= step; frame = (frame + step) % T; render(); }
    }
    last = now;
    window.requestAnimationFrame(tick);
  }
  button.addEventListener("click", function () { playing = !playing; button.textContent = playing ? "pause" : "play"; });
  slider.addEventListener("input", function () { frame = parseInt(slider.value, 10); acc = 0; render(); });
  var drag = null;
  canvas.addEventListener("mousedown", function (e) { drag = [e.clientX, e.clientY]; });
  window.addEventListener("mouseup", function () { drag = null; });
  window.addEventListener("mousemove", function (e) {
    if (!drag) return;
    cam.az -= (e.clientX - drag[0]) * 0.01;
    cam.el = Math.max(-0.2, Math.min(1.5, cam.el + (e.clientY - drag[1]) * 0.01));
    drag = [e.clientX, e.clientY]; render();
  });
  canvas.addEventListener("wheel", function (e) {
    e.preventDefault(); cam.dist = Math.max(0.5, Math.min(20, cam.dist * (e.deltaY > 0 ? 1.1 : 0.9))); render();
  }, { passive: false });
  function resize() {
    var r = canvas.getBoundingClientRect();
    canvas.width = Math.max(200, Math.round(r.width)); canvas.height = Math.max(150, Math.round(r.height));
    render();
  }
  window.addEventListener("resize", resize);
  resize();  // draws frame 0 synchronously, so a screenshot right after load shows the robot
  body.setAttribute("data-ready", "1");
  window.requestAnimationFrame(tick);
})();
