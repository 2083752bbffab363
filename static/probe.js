// Probe trials: the arena on a canvas, drawn as the videos draw it (training/render: the floor,
// the wall ring, each robot a disc with a darker edge and its number in white; colours and sizes
// come from the server, app/probe/look.py), the probe disc steered by the mouse, a finger or the
// arrow keys, and the live frames of the server's simulation over a WebSocket, interpolated
// between its steps at the display's rate. Before the answer nothing here knows the leader or the
// goal; the review (after it) fetches the whole trial with both and replays it.
(function () {
  "use strict";

  var SEND_MS = 50;        // targets go out at 20 Hz
  var KEY_SPEED = 0.9;     // world units a second the arrow keys move the target

  function rgb(c, a) { return "rgba(" + c[0] + "," + c[1] + "," + c[2] + "," + (a === undefined ? 1 : a) + ")"; }

  function Painter(canvas, look) {
    this.canvas = canvas; this.look = look;
    canvas.width = look.size; canvas.height = look.size;
    this.ctx = canvas.getContext("2d");
    this.scale = look.size / (2 * look.view);
  }
  Painter.prototype.px = function (p) {
    return [(p[0] + this.look.view) * this.scale, (this.look.view - p[1]) * this.scale];
  };
  Painter.prototype.disc = function (p, r, colour) {
    var c = this.ctx;
    c.beginPath(); c.arc(p[0], p[1], Math.max(r, 0), 0, 2 * Math.PI); c.fillStyle = colour; c.fill();
  };
  Painter.prototype.arena = function () {
    var c = this.ctx, L = this.look, lo = this.px([-1, 1]), hi = this.px([1, -1]), w = L.wall_width;
    c.fillStyle = rgb(L.outside); c.fillRect(0, 0, L.size, L.size);
    c.fillStyle = rgb(L.wall); c.fillRect(lo[0] - w, lo[1] - w, hi[0] - lo[0] + 2 * w, hi[1] - lo[1] + 2 * w);
    c.fillStyle = rgb(L.background); c.fillRect(lo[0], lo[1], hi[0] - lo[0], hi[1] - lo[1]);
  };
  Painter.prototype.goal = function (goal, review) {
    var g = this.px(goal), c = this.ctx, ring = Math.max(1, this.look.size / 320);
    this.disc(g, review.goal_px, rgb(review.goal, 0.18));
    c.beginPath(); c.arc(g[0], g[1], review.goal_px - ring / 2, 0, 2 * Math.PI);
    c.lineWidth = ring; c.strokeStyle = rgb(review.goal, 0.85); c.stroke();
    this.disc(g, review.goal_dot_px, rgb(review.goal_dot));
  };
  Painter.prototype.robot = function (p, label, lead) {
    var L = this.look, c = this.ctx, r = L.radius_px, q = this.px(p);
    this.disc(q, r, rgb(lead ? lead.lead_edge : L.agent_edge));
    this.disc(q, r - L.edge_px, rgb(lead ? lead.lead : L.agent));
    if (r < 3) { return; }  // below that a number is a smudge (as in the videos)
    var text = String(label), size = r / 0.73;  // digits about one radius high
    c.font = "bold " + size + "px 'DejaVu Sans', Verdana, sans-serif";
    var m = c.measureText(text);
    if (m.width > 1.5 * r) { size *= 1.5 * r / m.width; c.font = "bold " + size + "px 'DejaVu Sans', Verdana, sans-serif"; m = c.measureText(text); }
    var up = m.actualBoundingBoxAscent || size * 0.73, down = m.actualBoundingBoxDescent || 0;
    c.fillStyle = rgb(L.text); c.textAlign = "center"; c.textBaseline = "alphabetic";
    c.fillText(text, q[0], q[1] + (up - down) / 2);
  };
  Painter.prototype.probe = function (p, target) {
    var L = this.look, c = this.ctx, r = L.radius_px, q = this.px(p);
    if (target) {
      var t = this.px(target), k = r * 0.6;
      c.strokeStyle = rgb(L.probe_edge, 0.5); c.lineWidth = Math.max(1, r * 0.15);
      c.beginPath(); c.moveTo(t[0] - k, t[1]); c.lineTo(t[0] + k, t[1]); c.moveTo(t[0], t[1] - k); c.lineTo(t[0], t[1] + k); c.stroke();
    }
    this.disc(q, r, rgb(L.probe_edge));
    this.disc(q, r * 0.62, rgb(L.probe));
    this.disc(q, r * 0.22, rgb(L.probe_edge));
  };
  Painter.prototype.scene = function (robots, labels, probe, opts) {
    opts = opts || {};
    this.arena();
    if (opts.goal) { this.goal(opts.goal, opts.review); }
    for (var i = 0; i < robots.length; i++) {
      this.robot(robots[i], labels[i], opts.leader === labels[i] ? opts.review : null);
    }
    this.probe(probe, opts.target);
  };
  Painter.prototype.world = function (clientX, clientY) {
    var box = this.canvas.getBoundingClientRect(), s = this.look.size;
    var x = (clientX - box.left) / box.width * s, y = (clientY - box.top) / box.height * s;
    return [x / this.scale - this.look.view, this.look.view - y / this.scale];
  };

  function lerp(a, b, w) { return [a[0] + (b[0] - a[0]) * w, a[1] + (b[1] - a[1]) * w]; }

  // One probe trial on ``canvas``; ``hooks``: frame(simSeconds), stopped(msg), ended(msg), closed(code, reason).
  function open(canvas, trial, hooks) {
    var painter = new Painter(canvas, trial.probe.look);
    var labels = trial.labels, stepMs = 100, dt = 0.1;
    var prev = null, cur = null, curAt = 0, target = null, sentTarget = null, done = false;
    var ws = null, retry = 500, keys = {}, raf = 0, sender = 0, lastKey = 0, finished = false;

    function frameOf(msg) { return {step: msg.step, robots: msg.robots, probe: msg.probe}; }
    function take(msg) {
      prev = cur || frameOf(msg); cur = frameOf(msg); curAt = performance.now();
      if (prev.step < cur.step - 1 || prev.step > cur.step) { prev = cur; }
    }
    function draw() {
      if (cur) {
        var w = Math.min(1, (performance.now() - curAt) / stepMs);
        var robots = cur.robots.map(function (p, i) { return lerp(prev.robots[i], p, done ? 1 : w); });
        painter.scene(robots, labels, lerp(prev.probe, cur.probe, done ? 1 : w), {target: done ? null : target});
      }
      if (!finished) { raf = requestAnimationFrame(draw); }
    }
    function connect() {
      var url = (location.protocol === "https:" ? "wss://" : "ws://") + location.host + trial.probe.socket;
      ws = new WebSocket(url);
      ws.onmessage = function (e) {
        var msg = JSON.parse(e.data);
        retry = 500;
        if (msg.type === "start") {
          stepMs = 1000 * msg.dt; dt = msg.dt; take(msg); prev = cur;
          if (!target) { target = msg.target; }
          if (msg.state === "stopped" || msg.state === "ended") { done = true; }
        } else { take(msg); }
        if (msg.type === "frame") { hooks.frame(msg.step * dt); }
        if (msg.type === "stopped") { done = true; hooks.stopped(msg); }
        if (msg.type === "ended") { done = true; hooks.ended(msg); }
      };
      ws.onclose = function (e) {
        if (finished || done) { return; }
        if (e.code >= 4000) { hooks.closed(e.code, e.reason); return; }
        hooks.closed(e.code, "Connection lost; reconnecting… (the robots wait for you)");
        setTimeout(connect, retry); retry = Math.min(retry * 2, 5000);
      };
    }
    function send() {
      var now = performance.now(), dx = 0, dy = 0;
      if (keys.ArrowLeft) { dx -= 1; } if (keys.ArrowRight) { dx += 1; }
      if (keys.ArrowUp) { dy += 1; } if (keys.ArrowDown) { dy -= 1; }
      if ((dx || dy) && target) {
        var step = KEY_SPEED * Math.min(now - lastKey, 200) / 1000;
        target = [Math.max(-0.95, Math.min(0.95, target[0] + dx * step)), Math.max(-0.95, Math.min(0.95, target[1] + dy * step))];
      }
      lastKey = now;
      if (!done && target && ws && ws.readyState === 1 && (!sentTarget || sentTarget[0] !== target[0] || sentTarget[1] !== target[1])) {
        ws.send(JSON.stringify({t: "target", x: +target[0].toFixed(4), y: +target[1].toFixed(4)}));
        sentTarget = target.slice();
      }
    }
    function point(e) {
      if (done) { return; }
      if (e.type === "pointerdown") { canvas.setPointerCapture(e.pointerId); }
      if (e.type === "pointermove" && !e.buttons) { return; }  // drag (mouse button or finger down)
      target = painter.world(e.clientX, e.clientY);
      e.preventDefault();
    }
    function keydown(e) {
      if (done || (e.target && e.target.tagName === "INPUT")) { return; }  // the slider keeps its keys
      if (e.key.indexOf("Arrow") === 0) { keys[e.key] = true; e.preventDefault(); }
    }
    function keyup(e) { delete keys[e.key]; }
    canvas.addEventListener("pointerdown", point);
    canvas.addEventListener("pointermove", point);
    document.addEventListener("keydown", keydown);
    document.addEventListener("keyup", keyup);
    var hint = document.getElementById("probe-hint");
    if (hint) { hint.classList.remove("hidden"); }
    sender = setInterval(send, SEND_MS);
    connect();
    raf = requestAnimationFrame(draw);

    function close() {
      finished = true;
      if (hint) { hint.classList.add("hidden"); }
      clearInterval(sender); cancelAnimationFrame(raf);
      canvas.removeEventListener("pointerdown", point);
      canvas.removeEventListener("pointermove", point);
      document.removeEventListener("keydown", keydown);
      document.removeEventListener("keyup", keyup);
      if (ws && ws.readyState <= 1) { ws.close(1000); }
    }
    // The review: the trial again, at its own pace, with the leader coloured and the goal shown.
    async function review(url) {
      close();
      var res = await fetch(url, {credentials: "same-origin"});
      if (!res.ok) { return; }
      var data = await res.json(), look = Object.assign({}, trial.probe.look, data.look || {});
      var steps = data.robots.length - 1, started = performance.now(), ms = 1000 * data.dt;
      var opts = {goal: data.goal, leader: data.leader, review: look};
      canvas.dataset.review = "playing";
      function play() {
        var s = Math.min((performance.now() - started) / ms, steps), i = Math.floor(s), w = s - i, j = Math.min(i + 1, steps);
        var robots = data.robots[i].map(function (p, k) { return lerp(p, data.robots[j][k], w); });
        painter.scene(robots, data.labels, lerp(data.probe[i], data.probe[j], w), opts);
        canvas.dataset.reviewStep = String(i);
        if (s < steps && canvas.dataset.review === "playing") { requestAnimationFrame(play); } else { canvas.dataset.review = "done"; if (hooks.reviewed) { hooks.reviewed(); } }
      }
      api.replay = function () { started = performance.now(); canvas.dataset.review = "playing"; requestAnimationFrame(play); };
      requestAnimationFrame(play);
    }
    var api = {
      stop: function () { if (ws && ws.readyState === 1 && !done) { ws.send(JSON.stringify({t: "stop", client_ms: performance.now()})); } },
      close: close, review: review, replay: function () {},
      target: function () { return target; }
    };
    return api;
  }

  window.LeaderidProbe = {open: open, Painter: Painter};
})();
