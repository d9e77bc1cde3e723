/* The phasewise viewer's script: draws the scene embedded in the page (joint world positions from phasewise's
 * own forward kinematics, Y up, whole millimetres; lanes and camera angles from src/plot/viewer.rs) with a
 * small perspective camera on a Canvas2D. It loads nothing.
 *
 * Hook for tests and scripts, window.phasewiseViewer:
 *   frameCount, clipCount   frames on the timeline, clips drawn
 *   frame                   the frame shown
 *   setFrame(i)             pause, show frame i (clamped) and draw it now; returns the frame shown
 *   play(), pause()
 *   setLayout(name)         'side' (each clip in its own lane) or 'overlay'; refits the camera and draws now
 *   layout                  the layout's name
 *   project(c, f, j)        [x, y], the viewport CSS pixel where joint j of clip c at frame f is drawn (null
 *                           behind the camera); projectKeyframe(c, j): the keyframe's joint j in clip c's lane
 *   camera                  {eye, target, up, yaw, pitch, distance, fovY, near, width, height, left, top}:
 *                           a world point p (cm) plus its clip's offset lands at x = left + width/2 + k*xc/zc,
 *                           y = top + height/2 - k*yc/zc, with k = (height/2)/tan(fovY/2) and (xc, yc, zc) its
 *                           right, up and forward coordinates from the eye (right = forward x up)
 *   offsets                 the world offset (cm) of each clip in this layout
 *   colors                  each clip's CSS colour
 *   drawCount               how many times the scene was drawn
 * document.documentElement.dataset.ready is "true" after the first draw; dataset.frame is the frame drawn.
 * A URL fragment such as #frame=12&layout=overlay sets the start; the page then starts paused.
 */
(function () {
  'use strict';
  const scene = JSON.parse(document.getElementById('scene').textContent);
  const canvas = document.getElementById('view');
  const g = canvas.getContext('2d');
  const $ = (id) => document.getElementById(id);
  const N = Math.max(1, scene.frames);
  const clips = scene.clips;
  const key = scene.keyframe;
  const NEAR = 5;
  const FIT_MARGIN = 0.88;

  let frame = 0;
  let playing = false;
  let speed = 1;
  let loop = true;
  let layoutName = clips.length > 1 ? 'side' : 'overlay';
  let cam = null;
  let moved = false;
  let drawCount = 0;
  let W = 1, H = 1, dpr = 1;

  // --- vectors and the camera -------------------------------------------------------------------------
  const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
  const add = (a, b) => [a[0] + b[0], a[1] + b[1], a[2] + b[2]];
  const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
  const scale = (a, s) => [a[0] * s, a[1] * s, a[2] * s];

  function basis(c) {
    const cp = Math.cos(c.pitch), sp = Math.sin(c.pitch), cy = Math.cos(c.yaw), sy = Math.sin(c.yaw);
    const f = [-cp * sy, -sp, -cp * cy];
    const r = [cy, 0, -sy];
    const u = [r[1] * f[2] - r[2] * f[1], r[2] * f[0] - r[0] * f[2], r[0] * f[1] - r[1] * f[0]];
    return { f, r, u };
  }
  const eye = (c) => sub(c.target, scale(basis(c).f, c.distance));

  function toCamera(p) {
    const b = basis(cam);
    const d = sub(p, eye(cam));
    return [dot(d, b.r), dot(d, b.u), dot(d, b.f)];
  }
  function cameraToPx(c) {
    if (!(c[2] >= NEAR)) return null;
    const k = (H / 2) / Math.tan(cam.fovY / 2);
    return [W / 2 + k * c[0] / c[2], H / 2 - k * c[1] / c[2]];
  }
  const toPx = (p) => cameraToPx(toCamera(p));

  // The same closed form as Camera::fit in viewer.rs: back off until every corner is inside, a margin left.
  function fit() {
    const L = scene.layouts[layoutName];
    cam = { target: L.camera.target.slice(), yaw: L.camera.yaw, pitch: L.camera.pitch, fovY: L.camera.fovY, distance: 100 };
    const ty = Math.tan(cam.fovY / 2) * FIT_MARGIN, tx = ty * Math.max(0.1, W / H);
    const b = basis(cam);
    let d = 100;
    for (const c of L.corners) {
      const v = sub(c, cam.target);
      const need = Math.max(Math.abs(dot(v, b.r)) / tx, Math.abs(dot(v, b.u)) / ty) - dot(v, b.f);
      if (isFinite(need)) d = Math.max(d, need);
    }
    cam.distance = d;
    moved = false;
  }

  // --- the scene's data -------------------------------------------------------------------------------
  function pos(c, f, j) {
    const f2 = Math.min(Math.max(0, f), c.frames - 1);
    const i = 3 * (f2 * c.joints + j);
    return [c.pos[i] / 10, c.pos[i + 1] / 10, c.pos[i + 2] / 10];
  }
  const offset = (i) => scene.layouts[layoutName].offsets[i];

  // --- drawing ----------------------------------------------------------------------------------------
  function segment3(a, b) {
    let p = toCamera(a), q = toCamera(b);
    if (p[2] < NEAR && q[2] < NEAR) return;
    if (p[2] < NEAR || q[2] < NEAR) {
      const t = (NEAR - p[2]) / (q[2] - p[2]);
      const cut = [p[0] + (q[0] - p[0]) * t, p[1] + (q[1] - p[1]) * t, NEAR];
      if (p[2] < NEAR) p = cut; else q = cut;
    }
    const s = cameraToPx(p), e = cameraToPx(q);
    g.moveTo(s[0], s[1]);
    g.lineTo(e[0], e[1]);
  }

  function drawFigure(c, f, o, color, width, radius) {
    g.strokeStyle = color;
    g.fillStyle = color;
    g.lineWidth = width;
    g.lineCap = 'round';
    g.beginPath();
    for (const [p, j] of c.bones) segment3(add(pos(c, f, p), o), add(pos(c, f, j), o));
    g.stroke();
    g.beginPath();
    for (const j of c.shown) {
      const s = toPx(add(pos(c, f, j), o));
      if (s) { g.moveTo(s[0] + radius, s[1]); g.arc(s[0], s[1], radius, 0, 2 * Math.PI); }
    }
    g.fill();
  }

  function resize() {
    const r = canvas.getBoundingClientRect();
    dpr = window.devicePixelRatio || 1;
    const w = Math.max(1, Math.round(r.width)), h = Math.max(1, Math.round(r.height));
    if (w !== W || h !== H || canvas.width !== Math.round(w * dpr)) {
      W = w; H = h;
      canvas.width = Math.round(w * dpr);
      canvas.height = Math.round(h * dpr);
      if (!moved) fit();
    }
  }

  function draw() {
    // The text below the picture first: a line that grows would otherwise resize the canvas after drawing.
    updateControls();
    resize();
    g.setTransform(dpr, 0, 0, dpr, 0, 0);
    g.globalAlpha = 1;
    g.fillStyle = '#ffffff';
    g.fillRect(0, 0, W, H);
    // The ground grid.
    const L = scene.layouts[layoutName];
    const [x0, z0, x1, z1] = L.grid, y = L.ground, step = L.gridStep;
    g.strokeStyle = '#d6d6d6';
    g.lineWidth = 1;
    g.beginPath();
    for (let x = x0; x <= x1 + 1e-9; x += step) segment3([x, y, z0], [x, y, z1]);
    for (let z = z0; z <= z1 + 1e-9; z += step) segment3([x0, y, z], [x1, y, z]);
    g.stroke();
    // Far lanes first, so nearer figures cover them.
    const depth = (i) => {
      const c = clips[i];
      let s = [0, 0, 0];
      for (const j of c.shown) s = add(s, pos(c, frame, j));
      return toCamera(add(scale(s, 1 / Math.max(1, c.shown.length)), offset(i)))[2];
    };
    const order = clips.map((_, i) => i).sort((a, b) => depth(b) - depth(a));
    const lanes = layoutName === 'side' ? order : [];
    if (key && layoutName !== 'side') {
      g.globalAlpha = key.alpha;
      drawFigure(key, 0, [0, 0, 0], key.color, 4, 2.5);
      g.globalAlpha = 1;
    }
    for (const i of order) {
      if (key && lanes.length) {
        g.globalAlpha = key.alpha;
        drawFigure(key, 0, offset(i), key.color, 4, 2.5);
        g.globalAlpha = 1;
      }
      const c = clips[i];
      drawFigure(c, frame, offset(i), c.color, 3, 3.5);
      // The label above the highest joint.
      let top = null;
      for (const j of c.shown) {
        const p = add(pos(c, frame, j), offset(i));
        if (!top || p[1] > top[1]) top = p;
      }
      const s = top && toPx(top);
      if (s) {
        g.font = '600 13px system-ui, sans-serif';
        g.textAlign = 'center';
        g.textBaseline = 'bottom';
        g.fillStyle = c.color;
        g.fillText(c.label, s[0], s[1] - 10);
      }
    }
    drawCount += 1;
    document.documentElement.dataset.frame = String(frame);
    document.documentElement.dataset.ready = 'true';
  }

  // --- controls ---------------------------------------------------------------------------------------
  function segmentOf(f) {
    for (const s of scene.segments) if (f >= s.start && f < s.end) return s.name;
    return '';
  }

  function updateControls() {
    $('slider').value = String(frame);
    $('play').textContent = playing ? 'pause' : 'play';
    $('layout').textContent = layoutName === 'side' ? 'overlay' : 'side by side';
    const seg = segmentOf(frame);
    const atKey = key && frame === key.frame;
    $('status').innerHTML = '';
    const b = document.createElement('b');
    b.textContent = 'frame ' + frame + ' / ' + (N - 1);
    $('status').append(b, seg ? ' \u00b7 ' + seg : '', atKey ? ' \u00b7 keyframe' : '');
    const dist = $('distance');
    dist.innerHTML = '';
    if (key && frame === N - 1) {
      dist.append('distance to the keyframe (mean over joints): ');
      clips.forEach((c, i) => {
        if (c.keyframeDistanceCm === null) return;
        const s = document.createElement('span');
        s.style.color = c.color;
        s.textContent = c.label + ' ' + c.keyframeDistanceCm.toFixed(1) + ' cm';
        dist.append(i ? ', ' : '', s);
      });
    } else if (key) {
      dist.textContent = 'keyframe (grey ghost) at frame ' + key.frame;
    }
  }

  function buildStatic() {
    document.title = scene.title || 'phasewise viewer';
    $('title').textContent = scene.title || 'phasewise viewer';
    const legend = $('legend');
    for (const c of clips) {
      const item = document.createElement('span');
      const sw = document.createElement('span');
      sw.className = 'swatch';
      sw.style.background = c.color;
      item.append(sw, c.label);
      legend.append(item);
    }
    if (key) {
      const item = document.createElement('span');
      const sw = document.createElement('span');
      sw.className = 'swatch ghost';
      item.append(sw, key.label);
      legend.append(item);
    }
    const segs = $('segments');
    const parts = scene.segments.slice();
    if (key) parts.push({ name: 'keyframe', start: key.frame, end: key.frame + 1 });
    for (const s of parts) {
      const d = document.createElement('div');
      d.className = 'segment ' + s.name;
      d.style.left = (100 * s.start / N) + '%';
      d.style.width = (100 * (s.end - s.start) / N) + '%';
      d.textContent = s.name === 'keyframe' ? '' : s.name;
      d.title = s.name + ': frames ' + s.start + '-' + (s.end - 1);
      segs.append(d);
    }
    $('slider').max = String(N - 1);
    if (clips.length < 2) $('layout').style.display = 'none';
  }

  function setFrame(i) {
    playing = false;
    frame = Math.min(N - 1, Math.max(0, Math.round(Number(i) || 0)));
    draw();
    return frame;
  }

  let last = null, acc = 0;
  function tick(t) {
    if (!playing) { last = null; return; }
    if (last !== null) {
      acc += (t - last) / 1000 * scene.fps * speed;
      const steps = Math.floor(acc);
      if (steps > 0) {
        acc -= steps;
        let f = frame + steps;
        if (f >= N) {
          if (loop) f %= N; else { f = N - 1; playing = false; }
        }
        frame = f;
        draw();
      }
    }
    last = t;
    requestAnimationFrame(tick);
  }
  function play() {
    if (playing) return;
    if (frame >= N - 1 && !loop) frame = 0;
    playing = true;
    acc = 0;
    updateControls();
    requestAnimationFrame(tick);
  }
  function pause() { playing = false; updateControls(); }
  function setLayout(name) {
    if (!scene.layouts[name]) return layoutName;
    layoutName = name;
    fit();
    draw();
    return layoutName;
  }

  $('play').addEventListener('click', () => (playing ? pause() : play()));
  $('slider').addEventListener('input', (e) => setFrame(e.target.value));
  $('speed').addEventListener('change', (e) => { speed = Number(e.target.value) || 1; });
  $('loop').addEventListener('change', (e) => { loop = e.target.checked; });
  $('layout').addEventListener('click', () => setLayout(layoutName === 'side' ? 'overlay' : 'side'));
  $('reset').addEventListener('click', () => { fit(); draw(); });
  window.addEventListener('resize', draw);
  // Any other change of the canvas' size (the page's text reflowing) redraws at the new size.
  if (window.ResizeObserver) {
    new ResizeObserver(() => {
      const r = canvas.getBoundingClientRect();
      if (Math.round(r.width) !== W || Math.round(r.height) !== H) draw();
    }).observe(canvas);
  }
  window.addEventListener('keydown', (e) => {
    if (e.target && e.target.tagName === 'SELECT') return;
    if (e.key === ' ') { e.preventDefault(); playing ? pause() : play(); }
    else if (e.key === 'ArrowRight') setFrame(frame + 1);
    else if (e.key === 'ArrowLeft') setFrame(frame - 1);
  });

  let drag = null;
  canvas.addEventListener('contextmenu', (e) => e.preventDefault());
  canvas.addEventListener('pointerdown', (e) => {
    drag = { x: e.clientX, y: e.clientY, pan: e.shiftKey || e.button === 1 || e.button === 2 };
    canvas.setPointerCapture(e.pointerId);
    canvas.classList.add('dragging');
  });
  canvas.addEventListener('pointermove', (e) => {
    if (!drag) return;
    const dx = e.clientX - drag.x, dy = e.clientY - drag.y;
    drag.x = e.clientX;
    drag.y = e.clientY;
    if (drag.pan) {
      // One pixel moves the scene one pixel at the target's depth.
      const s = cam.distance * 2 * Math.tan(cam.fovY / 2) / H;
      const b = basis(cam);
      cam.target = add(sub(cam.target, scale(b.r, dx * s)), scale(b.u, dy * s));
    } else {
      cam.yaw -= dx * 0.01;
      cam.pitch = Math.min(1.45, Math.max(-1.45, cam.pitch + dy * 0.01));
    }
    moved = true;
    draw();
  });
  const endDrag = () => { drag = null; canvas.classList.remove('dragging'); };
  canvas.addEventListener('pointerup', endDrag);
  canvas.addEventListener('pointercancel', endDrag);
  canvas.addEventListener('wheel', (e) => {
    e.preventDefault();
    cam.distance = Math.min(1e6, Math.max(20, cam.distance * Math.exp(e.deltaY * 0.0015)));
    moved = true;
    draw();
  }, { passive: false });

  function viewport(p) {
    if (!p) return null;
    const r = canvas.getBoundingClientRect();
    return [r.left + p[0], r.top + p[1]];
  }

  window.phasewiseViewer = {
    frameCount: N,
    clipCount: clips.length,
    get frame() { return frame; },
    get layout() { return layoutName; },
    get drawCount() { return drawCount; },
    get offsets() { return clips.map((_, i) => offset(i).slice()); },
    colors: clips.map((c) => c.color),
    setFrame,
    play,
    pause,
    setLayout,
    project(c, f, j) { return viewport(toPx(add(pos(clips[c], f, j), offset(c)))); },
    projectKeyframe(c, j) { return key ? viewport(toPx(add(pos(key, 0, j), offset(c)))) : null; },
    get camera() {
      const r = canvas.getBoundingClientRect();
      return { eye: eye(cam), target: cam.target.slice(), up: [0, 1, 0], yaw: cam.yaw, pitch: cam.pitch,
               distance: cam.distance, fovY: cam.fovY, near: NEAR, width: W, height: H, left: r.left, top: r.top };
    },
  };

  buildStatic();
  const hash = new URLSearchParams(location.hash.replace(/^#/, ''));
  if (hash.has('layout')) layoutName = scene.layouts[hash.get('layout')] ? hash.get('layout') : layoutName;
  resize();
  fit();
  if (hash.has('frame')) {
    setFrame(hash.get('frame'));
  } else {
    draw();
    play();
  }
})();
