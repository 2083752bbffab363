// The trial page: plays each question video with the countdown, stops on space (or the Stop
// button), takes the choice and the confidence, and sends them to the server. Every request that
// changes something goes through one queue: it is kept in localStorage and retried with the same
// idempotency key until the server confirms it, so a flaky connection or a reload loses nothing.
// The page never knows the leader before the server has stored the answer.
(function () {
  "use strict";

  var config = JSON.parse(document.getElementById("config").textContent);
  var csrf = document.getElementById("csrf").value;
  var $ = function (id) { return document.getElementById(id); };
  var video = $("video");
  var storageKey = "leaderid-queue-" + config.public_id;

  // ---- helpers -------------------------------------------------------------------------------
  function now() { return performance.now(); }
  function show(el, on) { el.classList.toggle("hidden", !on); }
  function newKey() {
    var bytes = new Uint8Array(16);
    window.crypto.getRandomValues(bytes);
    return Array.prototype.map.call(bytes, function (b) { return ("0" + b.toString(16)).slice(-2); }).join("");
  }
  function points(timeLeft) {
    var rule = config.score, seconds = config.seconds;
    var left = Math.min(Math.max(timeLeft, 0), seconds);
    var perSecond = rule.max_points / seconds;
    if (rule.rounding === "exact") { return Math.round(perSecond * left); }
    var whole = rule.rounding === "floor" ? Math.floor(left + 1e-6) : Math.ceil(left - 1e-6);
    return Math.round(perSecond * Math.max(whole, 0));
  }
  // The server scores from its own clock, which starts when a video is first issued and keeps
  // running through a reload: the countdown never shows more than that clock allows (the same
  // bound as app/participant/scoring.py), and after a stop it shows the server's own figure.
  // After a reload mid-video the server gives no grace (t.grace 0): the video resumes where
  // its clock is, so the badge can only go down through a reload.
  function serverLeft(at) {
    if (t.issued === undefined) { return config.seconds; }
    return config.seconds + t.grace - (at - t.issued) / 1000;
  }
  function serverTime() { return Math.max((now() - t.issued) / 1000, 0); }
  function shownPoints(videoTime, at) {
    return points(Math.min(config.seconds - videoTime, serverLeft(at)));
  }
  // source: "page" (the page's own reckoning) or "server" (a figure the server sent); the tests
  // read it to tell the two apart.
  function setBadge(value, source) {
    $("countdown").textContent = value;
    $("countdown").dataset.source = source || "page";
  }
  function setSaving(text) { $("saving").textContent = text || ""; show($("saving"), !!text); }
  function sleep(ms) { return new Promise(function (r) { setTimeout(r, ms); }); }
  function goTo(url) { window.location.assign(url); }

  // ---- the request queue ---------------------------------------------------------------------
  var queue = [];      // {url, body, waiter}
  var draining = false;
  function persist() {
    try {
      localStorage.setItem(storageKey, JSON.stringify(queue.map(function (q) { return {url: q.url, body: q.body}; })));
    } catch (e) { /* storage may be unavailable in a third-party frame; the queue still works */ }
  }
  function restore() {
    try {
      var saved = JSON.parse(localStorage.getItem(storageKey) || "[]");
      saved.forEach(function (q) { queue.push({url: q.url, body: q.body, waiter: null}); });
    } catch (e) { /* nothing saved */ }
  }
  function enqueue(url, body) {
    return new Promise(function (resolve) {
      queue.push({url: url, body: body, waiter: resolve});
      persist();
      drain();
    });
  }
  async function send(item) {
    var delay = 500;
    for (var attempt = 0; ; attempt++) {
      try {
        var res = await fetch(item.url, {
          method: "POST", credentials: "same-origin",
          headers: {"Content-Type": "application/json", "X-CSRF-Token": csrf},
          body: JSON.stringify(item.body)
        });
        var data = await res.json().catch(function () { return {}; });
        if (res.status === 401 || res.status === 410) { goTo(config.next_url); return {ok: false, status: res.status, data: data}; }
        if (res.ok || (res.status >= 400 && res.status < 500 && res.status !== 408 && res.status !== 429)) {
          return {ok: res.ok, status: res.status, data: data};
        }
      } catch (e) { /* network error: retry */ }
      setSaving("Saving… the connection is slow, retrying (your answer is kept).");
      await sleep(delay);
      delay = Math.min(delay * 2, 5000);
    }
  }
  async function drain() {
    if (draining) { return; }
    draining = true;
    while (queue.length) {
      var item = queue[0];
      var result = await send(item);
      queue.shift();
      persist();
      setSaving("");
      if (item.waiter) { item.waiter(result); }
    }
    draining = false;
  }
  async function getJSON(url) {
    var delay = 500;
    for (;;) {
      try {
        var res = await fetch(url, {credentials: "same-origin"});
        if (res.status === 401 || res.status === 410 || res.status === 409) { goTo(config.next_url); return null; }
        if (res.ok) { setSaving(""); return await res.json(); }
      } catch (e) { /* retry */ }
      setSaving("Connecting… retrying.");
      await sleep(delay);
      delay = Math.min(delay * 2, 5000);
    }
  }
  function waitForQueue() {
    return new Promise(function (resolve) {
      (function check() { if (!queue.length && !draining) { resolve(); } else { setTimeout(check, 100); } })();
    });
  }

  // ---- one trial -----------------------------------------------------------------------------
  var trial = null;
  var t = {};
  var state = "idle";  // idle | playing | stopped | ended | choosing | sent | feedback
  var choice = null, replays = 0, videoTime = null, answerKey = null, feedback = null, frame = 0;
  var moved = false;  // the confidence slider was moved in this trial
  var probe = null;   // a probe trial's canvas and socket (static/probe.js)
  function updateSubmit() {
    var waiting = config.confidence.require_move && !moved;
    $("submit").disabled = waiting || state !== "choosing";
    show($("confidence-hint"), waiting);
  }

  function setSources(urls, poster, onFail) {
    video.pause();
    while (video.firstChild) { video.removeChild(video.firstChild); }
    video.removeAttribute("src");
    if (poster) { video.poster = poster; } else { video.removeAttribute("poster"); }
    var sources = ["webm", "mp4"].filter(function (fmt) { return urls[fmt]; });
    sources.forEach(function (fmt, i) {
      var s = document.createElement("source");
      s.src = urls[fmt];
      s.type = fmt === "webm" ? "video/webm" : "video/mp4";
      if (i === sources.length - 1 && onFail) {
        // The last source failing means none could play (network or an expired link).
        s.addEventListener("error", onFail);
      }
      video.appendChild(s);
    });
    video.load();
  }
  function questionFailed() {
    if (state !== "idle" && state !== "playing") { return; }
    setSaving("The video did not load; trying again…");
    setTimeout(nextTrial, 2000);
  }
  function tick() {
    if (state === "playing") {
      setBadge(shownPoints(video.currentTime, now()));
      frame = requestAnimationFrame(tick);
    }
  }
  function label(tr) {
    var part = !tr.is_demo && tr.blocks > 1 ? "Part " + tr.block + " of " + tr.blocks + " · " : "";
    var kind = tr.mode === "probe" ? "Trial " : "Video ";
    return part + (tr.is_demo ? "Practice " : kind) + tr.number + " of " + tr.of +
      (tr.is_demo ? " (not scored)" : "");
  }
  function showChoices() {
    var box = $("choices");
    box.textContent = "";
    trial.labels.forEach(function (n) {
      var b = document.createElement("button");
      b.type = "button";
      b.className = "choice";
      b.textContent = String(n);
      b.dataset.label = String(n);
      b.setAttribute("aria-pressed", "false");
      b.addEventListener("click", function () { choose(n, b); });
      box.appendChild(b);
    });
    show($("choose"), true);
  }
  function choose(n, button) {
    if (state !== "stopped" && state !== "ended" && state !== "choosing") { return; }
    if (t.click === undefined) { t.click = now(); }
    choice = n;
    Array.prototype.forEach.call($("choices").children, function (b) {
      var on = b === button;
      b.classList.toggle("selected", on);
      b.setAttribute("aria-pressed", on ? "true" : "false");
    });
    state = "choosing";
    show($("confidence-box"), true);
    updateSubmit();
  }
  function stop() {
    if (state !== "playing") { return; }
    if (probe) { probe.stop(); showChoices(); state = "stopped"; $("stop").disabled = true; return; }
    video.pause();
    cancelAnimationFrame(frame);
    t.space = now();
    videoTime = video.currentTime;
    state = "stopped";
    setBadge(shownPoints(videoTime, t.space));
    $("stop").disabled = true;
    var stopped = trial;
    enqueue(config.trials_url + "/" + trial.token + "/stop", {video_time: videoTime, client_ms: t.space})
      .then(function (result) {
        // The server's figure for this stop replaces the page's estimate (until the feedback).
        if (result.ok && trial === stopped && state !== "feedback" && state !== "sent") {
          setBadge(result.data.points_if_right, "server");
        }
      });
    showChoices();
  }
  function ended() {
    if (state === "playing") {
      cancelAnimationFrame(frame);
      state = "ended";
      videoTime = null;
      setBadge(points(0));
      $("stop").disabled = true;
      show($("replay"), true);
      showChoices();
    } else if (state === "feedback") {
      show($("review-replay"), true);
    }
  }
  function begin(tr, score) {
    trial = tr;
    // Each condition has its own video length: the countdown runs over this trial's.
    if (tr.seconds) { config.seconds = tr.seconds; }
    t = {loaded: now()};
    t.issued = t.loaded - (tr.elapsed || 0) * 1000;
    t.grace = tr.grace_seconds === undefined ? config.score.grace_seconds : tr.grace_seconds;
    choice = null; replays = 0; videoTime = null; answerKey = null; feedback = null; moved = false;
    $("trial-label").textContent = label(tr);
    $("total-score").textContent = score;
    [$("choose"), $("confidence-box"), $("feedback"), $("replay")].forEach(function (el) { show(el, false); });
    var slider = $("confidence");
    slider.min = config.confidence.min; slider.max = config.confidence.max;
    slider.value = config.confidence.start;
    $("confidence-value").textContent = slider.value;
    $("confidence-label").textContent = config.confidence.label;
    $("conf-min").textContent = config.confidence.min;
    $("conf-max").textContent = config.confidence.max;
    $("submit").disabled = true;
    if (probe) { probe.close(); probe = null; }
    show(video, tr.mode !== "probe"); show($("probe-canvas"), tr.mode === "probe");
    if (tr.mode === "probe") { probeBegin(tr); return; }
    setSources(tr.video, tr.poster, questionFailed);
    if (tr.stopped) {
      // Reloaded after the space press: the score was fixed then; go straight to the choice.
      state = "stopped";
      videoTime = tr.stop_video_time;
      video.addEventListener("loadedmetadata", function once() {
        video.removeEventListener("loadedmetadata", once);
        video.currentTime = Math.min(videoTime, video.duration || videoTime);
      });
      if (tr.stop_points === null || tr.stop_points === undefined) {
        setBadge(shownPoints(videoTime, t.loaded));
      } else {
        setBadge(tr.stop_points, "server");
      }
      $("stop").disabled = true;
      showChoices();
      return;
    }
    state = "idle";
    setBadge(points(Math.min(config.seconds, serverLeft(now()))));
    $("stop").disabled = true;
    if (tr.resume) { resumeAtServerClock(); }
    var started = video.play();
    if (started && started.catch) {
      started.catch(function () { $("stop").disabled = false; $("stop").textContent = "Play"; });
    }
  }
  video.addEventListener("playing", function () {
    if (state === "idle") {
      state = "playing";
      t.play = now();
      $("stop").disabled = false;
      $("stop").innerHTML = "Stop <span class=\"hint\">(space)</span>";
      frame = requestAnimationFrame(tick);
    }
  });
  video.addEventListener("ended", ended);
  // A reload mid-video: play on from where the server's clock is (never earlier than what was
  // watched before the reload, which the clock bounds), or, past the end, go to the choice.
  function resumeAtServerClock() {
    var shown = trial;
    video.addEventListener("loadedmetadata", function once() {
      video.removeEventListener("loadedmetadata", once);
      if (trial !== shown || (state !== "idle" && state !== "playing")) { return; }
      var duration = video.duration || config.seconds;
      var at = serverTime();
      if (at >= duration - 0.05) {
        video.pause();
        video.currentTime = duration;
        state = "playing";
        ended();
        return;
      }
      video.currentTime = at;
    });
  }
  function probeBegin(tr) {
    state = tr.stopped ? "stopped" : "idle";
    if (tr.stopped) { videoTime = tr.stop_video_time; setBadge(tr.stop_points, "server"); showChoices(); }
    probe = window.LeaderidProbe.open($("probe-canvas"), tr, {
      frame: function (simTime) {
        if (state === "idle") { state = "playing"; t.play = now(); $("stop").disabled = false; }
        if (state === "playing") { setBadge(shownPoints(simTime, now())); }
      },
      stopped: function (msg) { videoTime = msg.step * 0.1; setBadge(msg.points_if_right, "server"); },
      ended: function () { if (state === "playing" || state === "idle") { state = "playing"; ended(); show($("replay"), false); } },
      closed: function (code, reason) { setSaving(reason || ("Closed (" + code + "); reload the page.")); }, reviewed: function () { show($("review-replay"), true); }
    });
  }

  async function submit() {
    if (state !== "choosing" || choice === null) { return; }
    if (config.confidence.require_move && !moved) { updateSubmit(); return; }
    state = "sent";
    $("submit").disabled = true;
    t.submit = now();
    answerKey = answerKey || newKey();
    var body = {
      idempotency_key: answerKey, choice: choice, confidence: parseInt($("confidence").value, 10),
      video_time: videoTime, loaded_ms: t.loaded, play_ms: t.play === undefined ? null : t.play,
      space_ms: t.space === undefined ? null : t.space, click_ms: t.click === undefined ? null : t.click,
      submit_ms: t.submit, replays: replays, confidence_moved: moved
    };
    setSaving("Saving…");
    var result = await enqueue(config.trials_url + "/" + trial.token + "/answer", body);
    setSaving("");
    if (!result.ok) {
      // Refused (e.g. answered from another tab): the server's state decides what comes next.
      nextTrial();
      return;
    }
    showFeedback(result.data);
  }
  function showFeedback(data) {
    feedback = data;
    state = "feedback";
    show($("choose"), false);
    show($("confidence-box"), false);
    show($("replay"), false);
    var right = data.correct ? "Right!" : "Wrong.";
    var pts = data.is_demo ? "Practice: " + data.score + " points, not counted." : "Points: " + data.score + ".";
    $("feedback-text").textContent = "The leader was " + data.leader + ". You chose " + data.choice +
      ". " + right + " " + pts;
    $("feedback-note").textContent = data.correct && data.clamped
      ? "The points count from when this video was first shown, not from where the video was " +
        "stopped (the page was reloaded, or the video was slow to start)."
      : "";
    show($("feedback-note"), !!(data.correct && data.clamped));
    // The badge shows what this answer scored: 0 for a wrong one, whatever the stop showed.
    setBadge(data.score, "server");
    $("feedback").classList.toggle("correct", !!data.correct);
    $("feedback").classList.toggle("wrong", !data.correct);
    $("total-score").textContent = data.total_score;
    show($("feedback"), true);
    show($("review-replay"), false);
    $("next").textContent = data.next_stage === "task" ? (probe ? "Next trial" : "Next video") : "Continue";
    if (probe) { probe.review(data.replay); } else { setSources(data.review, null); video.play().catch(function () { show($("review-replay"), true); }); }
    $("next").focus();
  }
  async function nextTrial() {
    await waitForQueue();
    var data = await getJSON(config.trial_url);
    if (!data) { return; }
    if (!data.trial) { goTo(data.next_url); return; }
    begin(data.trial, data.score);
  }

  // ---- inputs --------------------------------------------------------------------------------
  document.addEventListener("keydown", function (e) {
    if (e.code === "Space" || e.key === " ") {
      if (state === "playing" || state === "idle") { e.preventDefault(); }
      if (!e.repeat) { stop(); }
    }
  });
  $("stop").addEventListener("click", function () {
    if (state === "idle" && video.paused) { video.play(); return; }
    stop();
  });
  $("replay").addEventListener("click", function () {
    if (state !== "ended" && state !== "choosing") { return; }
    replays += 1;
    video.currentTime = 0;
    video.play();
  });
  $("review-replay").addEventListener("click", function () {
    if (probe) { probe.replay(); show($("review-replay"), false); return; }
    video.currentTime = 0;
    video.play();
    show($("review-replay"), false);
  });
  $("confidence").addEventListener("input", function () {
    $("confidence-value").textContent = this.value;
    moved = true;
    updateSubmit();
  });
  $("submit").addEventListener("click", submit);
  $("next").addEventListener("click", function () {
    if (state !== "feedback") { return; }
    if (feedback && feedback.next_stage !== "task") { goTo(feedback.next_url); return; }
    nextTrial();
  });

  restore();
  drain();
  nextTrial();
})();
