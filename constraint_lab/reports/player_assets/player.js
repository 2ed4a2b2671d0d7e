/* constraint_lab trajectory player.
 *
 * Plain Canvas 2D, no third-party code, no network: the page that inlines this file also
 * inlines its data (see constraint_lab/reports/player.py for the format).  A perspective
 * camera orbits a target; every frame projects the particles, sorts the visible constraint
 * primitives back to front (painter's algorithm: lines, triangles, markers) and draws them
 * in runs of one colour, so a 32x32 cloth (about 7000 primitives) draws in a few
 * milliseconds on one CPU core, GPU or not.
 *
 * Written without the two characters "<" "/" in a row (HTML in strings is "<\/b>"), so that it can be inlined in a
 * script element as it is (a unit test checks).
 */
var ConstraintLabPlayer = (function () {
  "use strict";

  var DOT = 0, LINE = 1, EDGE = 2, TRI = 3;           // primitive types, in drawing style order
  var NAN_BIN = 255;
  var BACKGROUND = "#15171c";
  var SPEEDS = [0.1, 0.25, 0.5, 1, 2, 4];

  // ------------------------------------------------------------------ data

  function bytes(b64) {
    var bin = atob(b64), out = new Uint8Array(bin.length);
    for (var i = 0; i < bin.length; i++) out[i] = bin.charCodeAt(i);
    return out;
  }
  function float32(b64) { var b = bytes(b64); return new Float32Array(b.buffer, 0, b.length >> 2); }
  function uint32(b64) { var b = bytes(b64); return new Uint32Array(b.buffer, 0, b.length >> 2); }
  function uint16(b64) { var b = bytes(b64); return new Uint16Array(b.buffer, 0, b.length >> 1); }

  /* |C| for every uint16 code: 0 is zero, `nan` is NaN, the others log10-spaced. */
  function valueTable(code) {
    var table = new Float64Array(65536), a = code.log10_lo, b = code.log10_hi, levels = code.levels;
    for (var c = 1; c < 65536; c++) table[c] = Math.pow(10, a + (c - 1) * (b - a) / (levels - 1));
    table[0] = 0;
    table[code.nan] = NaN;
    return table;
  }

  function fmt(v) {
    if (v === null || v === undefined || v !== v) return "n/a";
    if (v === 0) return "0";
    var a = Math.abs(v);
    if (a >= 0.01 && a < 1000) return String(Number(v.toPrecision(3)));
    return v.toExponential(2).replace("e+", "e");
  }

  function el(tag, cls, text) {
    var e = document.createElement(tag);
    if (cls) e.className = cls;
    if (text !== undefined) e.textContent = text;
    return e;
  }

  // ------------------------------------------------------------------ vectors

  function sub(a, b) { return [a[0] - b[0], a[1] - b[1], a[2] - b[2]]; }
  function add(a, b) { return [a[0] + b[0], a[1] + b[1], a[2] + b[2]]; }
  function scale(a, s) { return [a[0] * s, a[1] * s, a[2] * s]; }
  function dot(a, b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
  function cross(a, b) { return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]; }
  function unit(a) { var l = Math.sqrt(dot(a, a)) || 1; return scale(a, 1 / l); }
  function lift(p) { return [p[0], p[1], p.length > 2 ? p[2] : 0]; }

  // ------------------------------------------------------------------ player

  function Player(root, data) {
    var self = this;
    this.root = root;
    this.data = data;
    this.dim = data.dim;
    this.n = data.n;
    this.m = data.frames.length;
    this.times = data.times;
    this.positions = float32(data.positions);
    this.values = valueTable(data.violation_code);
    this.colors = data.color.map.map(function (c) { return "rgb(" + c[0] + "," + c[1] + "," + c[2] + ")"; });
    this.scaleMode = data.color.scale;
    this.range = data.color.range;
    this.lut = new Uint8Array(65536);
    this.pinned = data.pinned;
    this.groups = data.groups.map(function (g) {
      return { name: g.name, kind: g.kind, arity: g.arity, count: g.count, max: g.max,
               indices: uint32(g.indices), codes: uint16(g.violation), visible: true, now: 0 };
    });
    // on a dense mesh the particles hide the constraints' colours: off, a click away
    this.showParticles = this.n <= 400 || !data.groups.length;
    this.showFloor = true;
    this.frame = 0;
    this.playing = this.m > 1;
    this.speed = 1;
    this.clock = this.times[0];
    this.last = null;
    this.dirty = true;
    this.drawCount = 0;
    this.buildPrimitives();
    this.buildFloors();
    this.buildDom();
    this.updateLut();
    this.resetView();
    this.bindInput();
    var resize = function () { self.resize(); };
    if (window.ResizeObserver) new ResizeObserver(resize).observe(this.view);
    window.addEventListener("resize", resize);
    this.resize();
    var tick = function (ts) { self.tick(ts); window.requestAnimationFrame(tick); };
    window.requestAnimationFrame(tick);
  }

  /* One entry per thing drawn: a marker (arity 1), a line (arity 2), a triangle (arity 3) or
     each edge of a 4-or-more-point instance (tetrahedra as their six edges). */
  Player.prototype.buildPrimitives = function () {
    var total = 0, gi, g;
    for (gi = 0; gi < this.groups.length; gi++) {
      g = this.groups[gi];
      g.perInstance = g.arity <= 3 ? 1 : g.arity * (g.arity - 1) / 2;
      total += g.count * g.perInstance;
    }
    var type = new Uint8Array(total), group = new Uint16Array(total), inst = new Uint32Array(total);
    var va = new Int32Array(total), vb = new Int32Array(total), vc = new Int32Array(total);
    var p = 0;
    for (gi = 0; gi < this.groups.length; gi++) {
      g = this.groups[gi];
      var k = g.arity, idx = g.indices;
      for (var i = 0; i < g.count; i++) {
        var base = i * k;
        if (k <= 3) {
          type[p] = k === 1 ? DOT : k === 2 ? LINE : TRI;
          va[p] = idx[base]; vb[p] = k > 1 ? idx[base + 1] : -1; vc[p] = k > 2 ? idx[base + 2] : -1;
          group[p] = gi; inst[p] = i; p++;
        } else {
          for (var s = 0; s < k; s++) for (var t = s + 1; t < k; t++) {
            type[p] = EDGE; va[p] = idx[base + s]; vb[p] = idx[base + t]; vc[p] = -1;
            group[p] = gi; inst[p] = i; p++;
          }
        }
      }
    }
    this.prim = { count: total, type: type, group: group, inst: inst, a: va, b: vb, c: vc,
                  depth: new Float32Array(total), order: new Uint32Array(total) };
    this.px = new Float32Array(this.n);
    this.py = new Float32Array(this.n);
    this.pz = new Float32Array(this.n);
  };

  /* A square of each hinted plane around the whole run's bounding box (in 2D the plane is a
     line; it is extended along z so that orbiting shows it as a floor). */
  Player.prototype.buildFloors = function () {
    var lo = lift(this.data.bounds.lo), hi = lift(this.data.bounds.hi);
    var centre = scale(add(lo, hi), 0.5), extent = sub(hi, lo);
    var half = 0.75 * Math.max(extent[0], extent[1], extent[2], 1e-9);
    this.floors = this.data.planes.map(function (pl) {
      var nrm = unit(lift(pl.normal)), p0 = lift(pl.point);
      var c = sub(centre, scale(nrm, dot(sub(centre, p0), nrm)));
      var t1, t2;
      if (pl.normal.length === 2) {
        t1 = [-nrm[1], nrm[0], 0]; t2 = [0, 0, 1];
      } else {
        var helper = Math.abs(nrm[0]) < 0.9 ? [1, 0, 0] : [0, 0, 1];
        t1 = unit(cross(nrm, helper)); t2 = cross(nrm, t1);
      }
      return { centre: c, t1: scale(t1, half), t2: scale(t2, half) };
    });
  };

  Player.prototype.buildDom = function () {
    var self = this, d = this.data, root = this.root;
    root.textContent = "";
    if (d.note) root.appendChild(el("div", "clp-note", d.note));
    var main = root.appendChild(el("div", "clp-main"));
    this.view = main.appendChild(el("div", "clp-view"));
    this.canvas = this.view.appendChild(el("canvas"));
    this.ctx = this.canvas.getContext("2d");
    var pinnedText = this.pinned.length ? ", " + this.pinned.length + " pinned" : "";
    this.view.appendChild(el("div", "clp-title", d.name + " \u00b7 " + d.dim + "D \u00b7 " + d.n + " particles" + pinnedText));
    this.hud = this.view.appendChild(el("div", "clp-hud"));

    var side = main.appendChild(el("div", "clp-side"));
    side.appendChild(el("h3", null, "Constraints"));
    // groups of one constraint (a cloth's structural and shear springs are both "distance")
    // are numbered in the order the scene added them, so the legend tells them apart
    var total = {}, seen = {};
    this.groups.forEach(function (g) { total[g.name] = (total[g.name] || 0) + 1; });
    this.groups.forEach(function (g) {
      seen[g.name] = (seen[g.name] || 0) + 1;
      var shared = total[g.name] > 1;
      var shown = shared ? g.name + " #" + seen[g.name] : g.name;
      var label = side.appendChild(el("label"));
      var box = label.appendChild(el("input"));
      box.type = "checkbox"; box.checked = true;
      box.addEventListener("change", function () { g.visible = box.checked; self.dirty = true; });
      var name = label.appendChild(el("span", null, shown + " "));
      name.appendChild(el("small", null, "\u00d7" + g.count + (g.kind === "inequality" ? " \u2265" : "")));
      g.label = label.appendChild(el("span", "clp-group-max", ""));
      var which = shared ? " (group " + seen[g.name] + " of " + total[g.name] + " of '" + g.name +
        "', in the order the scene added them)" : "";
      label.title = shown + which + ": " + g.kind + ", " + g.arity + " points, " + g.count +
        " instances; right: the largest |C| of this frame (whole run: " + fmt(g.max) + ")";
      g.box = box;
    });
    if (!this.groups.length) side.appendChild(el("div", "clp-help", "no constraints"));
    var pl = side.appendChild(el("label"));
    var pbox = pl.appendChild(el("input"));
    pbox.type = "checkbox"; pbox.checked = this.showParticles;
    pbox.addEventListener("change", function () { self.showParticles = pbox.checked; self.dirty = true; });
    pl.appendChild(el("span", null, "particles "));
    pl.lastChild.appendChild(el("small", null, "\u00d7" + this.n + (this.pinned.length ? " (pinned: red squares)" : "")));
    if (this.floors.length) {
      var fl = side.appendChild(el("label"));
      var fbox = fl.appendChild(el("input"));
      fbox.type = "checkbox"; fbox.checked = true;
      fbox.addEventListener("change", function () { self.showFloor = fbox.checked; self.dirty = true; });
      fl.appendChild(el("span", null, "floor " + (this.floors.length > 1 ? "planes" : "plane")));
    }

    side.appendChild(el("h3", null, "Violation |C|"));
    var bar = side.appendChild(el("div", "clp-bar"));
    this.barCanvas = bar.appendChild(el("canvas"));
    this.barCanvas.width = 1; this.barCanvas.height = this.colors.length;
    this.ticks = bar.appendChild(el("div", "clp-ticks"));
    this.scaleButton = side.appendChild(el("button", "clp-scale"));
    this.scaleButton.title = "switch the colour scale between logarithmic and linear";
    this.scaleButton.addEventListener("click", function () {
      self.setScale(self.scaleMode === "log" ? "linear" : "log");
    });
    side.appendChild(el("div", "clp-help",
      "One scale for every group, in each constraint's own units; grey: not evaluable (degenerate)."));

    var help = side.appendChild(el("div", "clp-help"));
    help.innerHTML = "<b>Drag<\/b> orbit \u00b7 <b>Shift/right-drag<\/b> pan \u00b7 <b>wheel<\/b> zoom \u00b7 " +
      "<b>double-click<\/b> reset view<br><kbd>space<\/kbd> play/pause \u00b7 <kbd>\u2190<\/kbd><kbd>\u2192<\/kbd> step \u00b7 " +
      "<kbd>Home<\/kbd><kbd>End<\/kbd> first/last \u00b7 <kbd>R<\/kbd> reset view";
    if (d.settings && Object.keys(d.settings).length) {
      var det = side.appendChild(el("details", "clp-settings"));
      det.appendChild(el("summary", null, "run settings"));
      det.appendChild(el("pre", null, JSON.stringify(d.settings, null, 1)));
    }

    var controls = root.appendChild(el("div", "clp-controls"));
    this.playButton = controls.appendChild(el("button", "clp-play"));
    this.playButton.title = "play / pause (space)";
    this.playButton.addEventListener("click", function () { self.toggle(); });
    this.slider = controls.appendChild(el("input"));
    this.slider.type = "range"; this.slider.min = 0; this.slider.max = Math.max(this.m - 1, 0); this.slider.step = 1;
    this.slider.value = 0;
    this.slider.title = "time";
    this.slider.addEventListener("input", function () { self.pause(); self.seek(Number(self.slider.value)); });
    var speed = controls.appendChild(el("select"));
    speed.title = "playback speed";
    SPEEDS.forEach(function (s) {
      var o = speed.appendChild(el("option", null, s + "\u00d7")); o.value = s; if (s === 1) o.selected = true;
    });
    speed.addEventListener("change", function () { self.speed = Number(speed.value); });
    this.timeLabel = controls.appendChild(el("span", "clp-time"));
    var reset = controls.appendChild(el("button", null, "reset view"));
    reset.addEventListener("click", function () { self.resetView(); });
  };

  Player.prototype.bindInput = function () {
    var self = this, c = this.canvas, drag = null;
    c.addEventListener("contextmenu", function (e) { e.preventDefault(); });
    c.addEventListener("pointerdown", function (e) {
      drag = { x: e.clientX, y: e.clientY, pan: e.button !== 0 || e.shiftKey };
      c.setPointerCapture(e.pointerId);
      c.classList.add("clp-dragging");
      self.root.focus({ preventScroll: true });
    });
    c.addEventListener("pointermove", function (e) {
      if (!drag) return;
      var dx = e.clientX - drag.x, dy = e.clientY - drag.y;
      drag.x = e.clientX; drag.y = e.clientY;
      var cam = self.cam;
      if (drag.pan) {
        var perPixel = 2 * cam.dist * Math.tan(cam.fov / 2) / Math.max(c.clientHeight, 1);
        var basis = self.basis();
        cam.target = add(cam.target, add(scale(basis.r, -dx * perPixel), scale(basis.u, dy * perPixel)));
      } else {
        cam.yaw -= dx * 0.008;
        cam.pitch = Math.max(-1.55, Math.min(1.55, cam.pitch + dy * 0.008));
      }
      self.moved = true;
      self.dirty = true;
    });
    var end = function () { drag = null; c.classList.remove("clp-dragging"); };
    c.addEventListener("pointerup", end);
    c.addEventListener("pointercancel", end);
    c.addEventListener("wheel", function (e) {
      e.preventDefault();
      var cam = self.cam;
      cam.dist = Math.max(cam.home * 1e-3, Math.min(cam.home * 50, cam.dist * Math.exp(e.deltaY * 0.0015)));
      self.moved = true;
      self.dirty = true;
    }, { passive: false });
    c.addEventListener("dblclick", function () { self.resetView(); });
    this.root.addEventListener("keydown", function (e) {
      var key = e.key;
      if (key === " ") self.toggle();
      else if (key === "ArrowRight") { self.pause(); self.seek(Math.min(self.frame + 1, self.m - 1)); }
      else if (key === "ArrowLeft") { self.pause(); self.seek(Math.max(self.frame - 1, 0)); }
      else if (key === "Home") { self.pause(); self.seek(0); }
      else if (key === "End") { self.pause(); self.seek(self.m - 1); }
      else if (key === "r" || key === "R") self.resetView();
      else return;
      e.preventDefault();
    });
  };

  // ------------------------------------------------------------------ camera

  /* The home view: 3D from 30 degrees round the y axis and 20 above (as the GIFs), 2D face on;
     far enough that the whole run's bounding box fits the canvas with a margin. */
  Player.prototype.resetView = function () {
    var lo = lift(this.data.bounds.lo), hi = lift(this.data.bounds.hi);
    var three = this.dim === 3, fov = 35 * Math.PI / 180;
    this.cam = { target: scale(add(lo, hi), 0.5), yaw: three ? 30 * Math.PI / 180 : 0,
                 pitch: three ? 20 * Math.PI / 180 : 0, dist: 1, home: 1, fov: fov };
    var B = this.basis(), back = scale(B.f, -1), c = this.cam.target;
    var W = this.canvas.width || 4, H = this.canvas.height || 3;
    var tanV = 0.85 * Math.tan(fov / 2), tanH = tanV * W / H, dist = 0, size = 1e-9;
    for (var k = 0; k < 8; k++) {
      var corner = [k & 1 ? hi[0] : lo[0], k & 2 ? hi[1] : lo[1], k & 4 ? hi[2] : lo[2]];
      var v = sub(corner, c);
      size = Math.max(size, Math.abs(v[0]), Math.abs(v[1]), Math.abs(v[2]));
      dist = Math.max(dist, dot(v, back) + Math.abs(dot(v, B.r)) / tanH, dot(v, back) + Math.abs(dot(v, B.u)) / tanV);
    }
    dist = Math.max(dist, 2 * size, 1e-6);  // never inside the box
    this.cam.dist = this.cam.home = dist;
    this.moved = false;
    this.dirty = true;
  };

  Player.prototype.basis = function () {
    var cam = this.cam, cp = Math.cos(cam.pitch);
    var back = [cp * Math.sin(cam.yaw), Math.sin(cam.pitch), cp * Math.cos(cam.yaw)];
    var eye = add(cam.target, scale(back, cam.dist));
    var f = scale(back, -1);
    var r = unit(cross(f, [0, 1, 0]));
    return { eye: eye, f: f, r: r, u: cross(r, f) };
  };

  Player.prototype.resize = function () {
    var dpr = window.devicePixelRatio || 1;
    var w = Math.max(1, Math.round(this.view.clientWidth * dpr)), h = Math.max(1, Math.round(this.view.clientHeight * dpr));
    if (this.canvas.width !== w || this.canvas.height !== h) {
      this.canvas.width = w; this.canvas.height = h; this.dirty = true;
      if (!this.moved) this.resetView();  // the fit depends on the canvas's shape
    }
  };

  // ------------------------------------------------------------------ playback

  Player.prototype.play = function () {
    if (this.m < 2) return;
    if (this.frame >= this.m - 1) this.seek(0);
    this.playing = true; this.last = null; this.updateControls();
  };
  Player.prototype.pause = function () { this.playing = false; this.updateControls(); };
  Player.prototype.toggle = function () { if (this.playing) this.pause(); else this.play(); };
  Player.prototype.seek = function (i) {
    i = Math.max(0, Math.min(this.m - 1, Math.round(i)));
    this.frame = i; this.clock = this.times[i]; this.dirty = true;
  };

  Player.prototype.tick = function (ts) {
    if (this.playing && this.m > 1) {
      if (this.last !== null) {
        var t0 = this.times[0], t1 = this.times[this.m - 1];
        this.clock += Math.min(ts - this.last, 250) / 1000 * this.speed;
        if (this.clock > t1) this.clock = t0 + (t1 > t0 ? (this.clock - t1) % (t1 - t0) : 0);  // loop
        var i = this.frameAt(this.clock);
        if (i !== this.frame) { this.frame = i; this.dirty = true; }
      }
      this.last = ts;
    } else {
      this.last = null;
    }
    if (this.dirty) this.draw();
  };

  /* The last frame at or before time t (times increase). */
  Player.prototype.frameAt = function (t) {
    var lo = 0, hi = this.m - 1, times = this.times;
    while (lo < hi) { var mid = (lo + hi + 1) >> 1; if (times[mid] <= t) lo = mid; else hi = mid - 1; }
    return lo;
  };

  // ------------------------------------------------------------------ colour

  Player.prototype.setScale = function (mode) {
    this.scaleMode = mode; this.updateLut(); this.dirty = true;
  };

  /* colour bin of every code for the current scale and range */
  Player.prototype.updateLut = function () {
    var nb = this.colors.length, hi = this.range[1], lo = this.range[0], values = this.values, lut = this.lut;
    var log = this.scaleMode === "log";
    if (log && !(lo > 0)) lo = hi * 1e-6;
    var llo = Math.log(lo), span = log ? Math.log(hi) - llo : hi - lo;
    for (var c = 0; c < 65536; c++) {
      var v = values[c], t;
      if (v !== v) { lut[c] = NAN_BIN; continue; }
      if (v <= 0) t = 0;
      else t = log ? (Math.log(v) - llo) / span : (v - lo) / span;
      lut[c] = Math.round(Math.max(0, Math.min(1, t)) * (nb - 1));
    }
    this.drawColorBar(lo, hi, log);
    this.scaleButton.textContent = "scale: " + (log ? "log" : "linear") + " \u21c4";
  };

  Player.prototype.drawColorBar = function (lo, hi, log) {
    var g = this.barCanvas.getContext("2d"), nb = this.colors.length;
    for (var i = 0; i < nb; i++) { g.fillStyle = this.colors[nb - 1 - i]; g.fillRect(0, i, 1, 1); }
    var ticks = this.ticks, h = 150;
    ticks.textContent = "";
    var put = function (frac, text) {
      var s = ticks.appendChild(el("span", null, text)); s.style.top = (1 + (1 - frac) * h) + "px";
    };
    put(1, "\u2265 " + fmt(hi));
    put(0, (log ? "\u2264 " : "") + fmt(lo));
    if (log) {
      var a = Math.log10(lo), b = Math.log10(hi), step = Math.max(1, Math.ceil((b - a) / 6));
      for (var e = Math.ceil(a); e <= Math.floor(b); e += step) {
        var frac = (e - a) / (b - a);
        if (frac > 0.1 && frac < 0.9) put(frac, "1e" + e);  // clear of the end labels
      }
    } else {
      for (var j = 1; j < 4; j++) put(j / 4, fmt(lo + (hi - lo) * j / 4));
    }
  };

  // ------------------------------------------------------------------ drawing

  Player.prototype.updateControls = function () {
    this.playButton.textContent = this.playing ? "\u275a\u275a" : "\u25b6";
    this.slider.value = this.frame;
    var res = this.data.residual_infinite && this.data.residual_infinite[this.frame] ? Infinity :
      this.data.residual[this.frame];
    var nan = this.data.nonfinite ? this.data.nonfinite[this.frame] : 0;
    var total = this.data.frames_total, kept = this.m;
    this.timeLabel.textContent = "frame " + (this.frame + 1) + " / " + kept +
      (kept < total ? " (recorded " + (this.data.frames[this.frame] + 1) + " / " + total + ")" : "") +
      " \u00b7 t = " + this.times[this.frame].toFixed(3) + " s";
    this.hud.textContent = "residual (max |C|) " + (res === Infinity ? "\u221e (a C overflowed)" : fmt(res)) +
      (nan ? " \u00b7 " + nan + " NaN instance" + (nan > 1 ? "s" : "") + " left out" : "");
  };

  Player.prototype.draw = function () {
    this.dirty = false;
    this.drawCount++;
    var started = performance.now();
    var ctx = this.ctx, W = this.canvas.width, H = this.canvas.height, dpr = window.devicePixelRatio || 1;
    var B = this.basis(), cam = this.cam, focal = (H / 2) / Math.tan(cam.fov / 2), near = cam.dist * 0.01;
    ctx.setTransform(1, 0, 0, 1, 0, 0);
    ctx.fillStyle = BACKGROUND;
    ctx.fillRect(0, 0, W, H);

    // project the particles of this frame
    var n = this.n, d = this.dim, pos = this.positions, off = this.frame * n * d;
    var px = this.px, py = this.py, pz = this.pz, e = B.eye, r = B.r, u = B.u, f = B.f;
    for (var i = 0; i < n; i++) {
      var o = off + i * d;
      var x = pos[o] - e[0], y = pos[o + 1] - e[1], z = (d > 2 ? pos[o + 2] : 0) - e[2];
      var cz = x * f[0] + y * f[1] + z * f[2];
      var s = focal / Math.max(cz, 1e-12);
      px[i] = W / 2 + s * (x * r[0] + y * r[1] + z * r[2]);
      py[i] = H / 2 - s * (x * u[0] + y * u[1] + z * u[2]);
      pz[i] = cz;
    }
    var project = function (p) {
      var v = sub(p, e), cz = dot(v, f), s = focal / Math.max(cz, 1e-12);
      return [W / 2 + s * dot(v, r), H / 2 - s * dot(v, u), cz];
    };

    if (this.showFloor) this.drawFloors(ctx, project, near, dpr);
    // particles under the constraints: on a dense mesh they would hide its colours
    if (this.showParticles) this.drawParticles(ctx, near, dpr);

    // visible primitives in front of the camera, far to near
    var P = this.prim, groups = this.groups, count = 0, order = P.order, depth = P.depth;
    var type = P.type, pa = P.a, pb = P.b, pc = P.c, pg = P.group;
    for (var p = 0; p < P.count; p++) {
      if (!groups[pg[p]].visible) continue;
      var za = pz[pa[p]], zb = pb[p] >= 0 ? pz[pb[p]] : za, zc = pc[p] >= 0 ? pz[pc[p]] : za;
      if (za < near || zb < near || zc < near) continue;
      depth[p] = za + zb + zc;
      order[count++] = p;
    }
    var sorted = order.subarray(0, count);
    sorted.sort(function (a, b) { return depth[b] - depth[a]; });

    // per-instance colour bins of this frame, and each group's largest |C| now
    var bins = [], values = this.values, lut = this.lut, frame = this.frame;
    for (var gi = 0; gi < groups.length; gi++) {
      var g = groups[gi], k = g.count, codes = g.codes.subarray(frame * k, frame * k + k);
      var b = new Uint8Array(k), worst = 0, any = k === 0;
      for (var q = 0; q < k; q++) {
        b[q] = lut[codes[q]];
        var v = values[codes[q]];
        if (v === v) { any = true; if (v > worst) worst = v; }
      }
      bins.push(b);
      g.now = any ? worst : NaN;
      // code 1 holds everything at or below the stored floor (12 decades under the run's max)
      g.label.textContent = worst > 0 && worst <= values[1] ? "\u2264 " + fmt(values[1]) : fmt(g.now);
    }

    var colors = this.colors, inst = P.inst, curType = -1, curBin = -1;
    var flush = function () {
      if (curType === TRI) { ctx.fill(); ctx.stroke(); }
      else if (curType === DOT) ctx.fill();
      else if (curType >= 0) ctx.stroke();
    };
    ctx.lineJoin = "round";
    for (var si = 0; si < count; si++) {
      var pr = sorted[si], t = type[pr], bin = bins[pg[pr]][inst[pr]];
      if (t !== curType || bin !== curBin) {
        flush();
        curType = t; curBin = bin;
        var color = bin === NAN_BIN ? "#80848f" : colors[bin];
        ctx.beginPath();
        if (t === TRI) { ctx.globalAlpha = 0.6; ctx.fillStyle = color; ctx.strokeStyle = color; ctx.lineWidth = 0.6 * dpr; }
        else if (t === DOT) { ctx.globalAlpha = 1; ctx.fillStyle = color; }
        else { ctx.globalAlpha = t === EDGE ? 0.75 : 1; ctx.strokeStyle = color; ctx.lineWidth = (t === EDGE ? 1 : 2) * dpr; }
      }
      var A = pa[pr];
      if (t === DOT) {
        var rad = 3.2 * dpr;
        ctx.moveTo(px[A] + rad, py[A]);
        ctx.arc(px[A], py[A], rad, 0, 2 * Math.PI);
      } else {
        ctx.moveTo(px[A], py[A]);
        ctx.lineTo(px[pb[pr]], py[pb[pr]]);
        if (t === TRI) { ctx.lineTo(px[pc[pr]], py[pc[pr]]); ctx.closePath(); }
      }
    }
    flush();
    ctx.globalAlpha = 1;
    this.drawPinned(ctx, near, dpr);
    this.drawAxes(ctx, B, W, H, dpr);
    this.updateControls();
    this.drawMs = performance.now() - started;
  };

  Player.prototype.drawFloors = function (ctx, project, near, dpr) {
    var N = 10;
    for (var k = 0; k < this.floors.length; k++) {
      var fl = this.floors[k], corners = [], ok = true;
      var at = function (s, t) { return add(fl.centre, add(scale(fl.t1, s), scale(fl.t2, t))); };
      [[-1, -1], [1, -1], [1, 1], [-1, 1]].forEach(function (st) {
        var q = project(at(st[0], st[1])); if (q[2] < near) ok = false; corners.push(q);
      });
      if (ok) {
        ctx.beginPath();
        ctx.moveTo(corners[0][0], corners[0][1]);
        for (var c = 1; c < 4; c++) ctx.lineTo(corners[c][0], corners[c][1]);
        ctx.closePath();
        ctx.fillStyle = "rgba(140, 150, 170, 0.10)";
        ctx.fill();
      }
      ctx.beginPath();
      for (var g = 0; g <= N; g++) {
        var s = -1 + 2 * g / N;
        var segs = [[at(s, -1), at(s, 1)], [at(-1, s), at(1, s)]];
        for (var j = 0; j < 2; j++) {
          var A = project(segs[j][0]), Bq = project(segs[j][1]);
          if (A[2] < near || Bq[2] < near) continue;
          ctx.moveTo(A[0], A[1]); ctx.lineTo(Bq[0], Bq[1]);
        }
      }
      ctx.strokeStyle = "rgba(150, 160, 180, 0.35)";
      ctx.lineWidth = dpr;
      ctx.stroke();
    }
  };

  Player.prototype.drawParticles = function (ctx, near, dpr) {
    var n = this.n, px = this.px, py = this.py, pz = this.pz;
    var size = (n > 400 ? 1.5 : 3) * dpr, h = size / 2;
    ctx.fillStyle = "rgba(220, 224, 232, 0.8)";
    ctx.beginPath();
    for (var i = 0; i < n; i++) if (pz[i] >= near) ctx.rect(px[i] - h, py[i] - h, size, size);
    ctx.fill();
  };

  Player.prototype.drawPinned = function (ctx, near, dpr) {
    var px = this.px, py = this.py, pz = this.pz, pin = this.pinned, ps = 7 * dpr;
    ctx.beginPath();
    for (var j = 0; j < pin.length; j++) {
      var q = pin[j];
      if (pz[q] >= near) ctx.rect(px[q] - ps / 2, py[q] - ps / 2, ps, ps);
    }
    ctx.fillStyle = "#e5484d";
    ctx.fill();
    ctx.strokeStyle = "#ffffff";
    ctx.lineWidth = dpr;
    ctx.stroke();
  };

  /* x, y, z directions, bottom right */
  Player.prototype.drawAxes = function (ctx, B, W, H, dpr) {
    var cx = W - 34 * dpr, cy = H - 34 * dpr, len = 20 * dpr;
    var axes = [[[1, 0, 0], "#e5484d", "x"], [[0, 1, 0], "#46a758", "y"], [[0, 0, 1], "#3e8ed0", "z"]];
    if (this.dim === 2) axes.pop();
    ctx.font = (10 * dpr) + "px system-ui, sans-serif";
    ctx.lineWidth = 1.5 * dpr;
    axes.forEach(function (ax) {
      var x = dot(ax[0], B.r), y = dot(ax[0], B.u);
      ctx.beginPath(); ctx.moveTo(cx, cy); ctx.lineTo(cx + x * len, cy - y * len);
      ctx.strokeStyle = ax[1]; ctx.stroke();
      ctx.fillStyle = ax[1];
      ctx.fillText(ax[2], cx + x * (len + 7 * dpr) - 3 * dpr, cy - y * (len + 7 * dpr) + 3 * dpr);
    });
  };

  // ------------------------------------------------------------------ mounting

  function mount(id) {
    var root = document.getElementById(id);
    var script = document.getElementById(id + "-data");
    try {
      var data = JSON.parse(script.textContent);
      var player = new Player(root, data);
      root.clPlayer = player;
      return player;
    } catch (err) {
      root.textContent = "";
      root.appendChild(el("div", "clp-error", "The player could not start: " + err));
      throw err;
    }
  }

  return { mount: mount, Player: Player };
})();
