// SignVLA web app: camera frames -> server (WebSocket); landmarks, probabilities, commits,
// YES/NO/STOP and the robot camera back. No framework, no build step, no external requests.
"use strict";

(function () {
  const $ = (id) => document.getElementById(id);
  const params = new URLSearchParams(location.search);
  const TOKEN = params.get("token") || "";
  if (TOKEN && history.replaceState) {
    // The server has set an HttpOnly cookie; keep the secret out of the address bar.
    params.delete("token");
    const q = params.toString();
    history.replaceState(null, "", location.pathname + (q ? "?" + q : "") + location.hash);
  }
  const MAX_SIDE_W = 640, MAX_SIDE_H = 480;
  const JPEG_QUALITY = Math.min(0.95, Math.max(0.3, parseFloat(params.get("quality") || "0.8")));
  const HAND = [[0, 1], [1, 2], [2, 3], [3, 4], [0, 5], [5, 6], [6, 7], [7, 8], [5, 9], [9, 10],
    [10, 11], [11, 12], [9, 13], [13, 14], [14, 15], [15, 16], [13, 17], [0, 17], [17, 18],
    [18, 19], [19, 20]];

  const S = {
    ws: null, ready: false, fatal: false, retry: 0, seq: 0, inFlight: 0,
    maxInFlight: parseInt(params.get("inflight") || "0", 10) || 0,
    sent: 0, acked: 0, dropped: 0, serverMs: 0, lastHands: null, lastHandsAt: 0,
    state: null, robot: null, welcome: null, glossCount: 0, robotUrl: null, frameTimes: [],
    events: [], leftHanded: false, // the server's reading: a left-handed signer (the switch)
    // The robot's instruction slot as last heard (state and robot messages both carry it; the
    // higher version wins, so a late message never undoes a newer STOP, reset or command).
    slot: { instruction: null, stopped: false, version: -1 },
    page: "starting", // the one state the page shows (see pageState)
  };
  window.signvla = S; // for people debugging (and the browser test)

  // ------------------------------------------------------------------ announcements
  function announce(text, urgent) {
    // Urgent news (a command to confirm, a new instruction, STOP) goes to the assertive region,
    // the rest (each committed sign) to the polite one; #history keeps all of it, silently.
    if (urgent) {
      const el = $("announce");
      el.textContent = "";
      setTimeout(() => { el.textContent = text; }, 30);
    } else {
      const el = $("log");
      const p = document.createElement("p");
      p.textContent = text;
      el.appendChild(p);
      while (el.childNodes.length > 10) el.removeChild(el.firstChild);
    }
    const h = $("history");
    const li = document.createElement("li");
    li.textContent = text;
    h.appendChild(li);
    while (h.childNodes.length > 60) h.removeChild(h.firstChild);
  }
  function showError(text) {
    $("errors").textContent = text || "";
  }
  function showTypedError(text) {
    // next to the input that caused it, and gone with the next accepted sign or a reset
    $("typed-error").textContent = text || "";
  }
  function setConn(text, ok) {
    const el = $("conn");
    el.textContent = text;
    el.dataset.state = ok ? "ok" : "bad";
  }

  // ------------------------------------------------------------------ socket
  function connect() {
    const url = (location.protocol === "https:" ? "wss://" : "ws://") + location.host + "/ws";
    const ws = new WebSocket(url);
    ws.binaryType = "arraybuffer";
    S.ws = ws;
    S.inFlight = 0;
    setConn("Connecting\u2026", false);
    ws.onopen = () => {
      S.retry = 0;
      ws.send(JSON.stringify({ type: "hello", token: TOKEN, client: navigator.userAgent }));
    };
    ws.onmessage = (ev) => {
      if (typeof ev.data === "string") {
        let m;
        try { m = JSON.parse(ev.data); } catch (e) { return; }
        onMessage(m);
      } else {
        onBinary(ev.data);
      }
    };
    ws.onclose = (ev) => {
      S.ready = false;
      updateButtons();
      if (S.fatal || ev.code === 1008 || ev.code === 1013) {
        setConn("Disconnected: " + (ev.reason || "refused"), false);
        return;
      }
      setConn("Disconnected; reconnecting\u2026", false);
      S.retry = Math.min(S.retry + 1, 6);
      setTimeout(connect, 300 * Math.pow(2, S.retry));
    };
  }
  function send(obj) {
    if (S.ws && S.ws.readyState === WebSocket.OPEN) {
      S.ws.send(JSON.stringify(obj));
      return true;
    }
    return false;
  }

  function onMessage(m) {
    switch (m.type) {
      case "welcome": return onWelcome(m);
      case "frame":
        ack(m.seq);
        S.serverMs = m.ms;
        if (m.hands) { S.lastHands = m.hands; S.lastHandsAt = performance.now(); drawHands(); }
        renderProbs(m.top || []);
        handleEvents(m.events || []);
        if (m.commit) announce("Sign: " + m.commit.gloss, false);
        if (m.state) renderState(m.state);
        return;
      case "state":
        handleEvents(m.events || []);
        if (m.state) renderState(m.state);
        if ((m.events || []).some((e) => e.event !== "Rejected" && e.event !== "Ignored")) {
          showTypedError(""); // an accepted sign clears the last typed mistake
        }
        return;
      case "robot": return renderRobot(m);
      case "hand":
        S.leftHanded = !!m.left_handed;
        $("lefty").checked = S.leftHanded;
        announce(m.left_handed ? "Reading a left-handed signer." : "Reading a right-handed signer.", false);
        return;
      case "error":
        if (m.seq !== undefined) ack(m.seq);
        if (m.dropped) { S.dropped++; return; }
        if (m.fatal) S.fatal = true;
        if (m.about === "hand") $("lefty").checked = !!S.leftHanded; // the server's reading stays
        if (m.about === "gloss" || m.about === "yes" || m.about === "no") {
          showTypedError(m.error);
          const d = $("typed-details");
          if (m.about === "gloss" && d) d.open = true;
        } else {
          showError(m.error);
        }
        return;
      case "pong": return;
      default: return;
    }
  }
  function ack(seq) {
    if (typeof seq === "number") { S.inFlight = Math.max(0, S.inFlight - 1); S.acked++; }
  }

  function onWelcome(m) {
    S.welcome = m;
    S.ready = !!m.ready;
    if (!S.maxInFlight) S.maxInFlight = (m.limits && m.limits.max_in_flight) || 3;
    const t = m.task || {};
    $("task").textContent = "On the table: " + (t.objects ? t.objects.join(", ") : "?") +
      ". This scene's task: \u201c" + (t.instruction || "?") + "\u201d (suite " + t.suite +
      ", task " + t.task + "; policy " + m.policy + ").";
    S.leftHanded = !!m.left_handed;
    $("lefty").checked = S.leftHanded;
    const dl = $("gloss-list");
    dl.textContent = "";
    (m.glosses || []).filter((g) => g !== "IDLE").forEach((g) => {
      const o = document.createElement("option");
      o.value = g;
      dl.appendChild(o);
    });
    if (m.error) {
      setConn("Server error", false);
      showError("The server could not start: " + m.error);
    } else if (!m.ready) {
      setConn("Starting the recognizer and the robot\u2026", false);
    } else {
      setConn("Connected", true);
      showError("");
      announce("Connected. Sign a command, then YES. Space or Escape stops the robot.", true);
    }
    renderPage();
  }

  // ------------------------------------------------------------------ the page's state
  // One state at a time, derived from what the server last said; every view below renders
  // it, so no two parts of the page can disagree:
  //   error (the server could not start) | starting | acting | done (the confirmed
  //   instruction's task succeeded) | stopped | pending (the robot waits; a whole command
  //   waits for YES) | reading (an incomplete command so far) | idle (waiting for a command).
  // The robot's state wins the headline; a command waiting while the robot acts or holds is
  // shown in the "Waiting for YES" row below it, never instead of it.
  function updateSlot(instruction, stopped, version) {
    if (typeof version !== "number" || version > S.slot.version) {
      S.slot = { instruction: instruction || null, stopped: !!stopped,
        version: typeof version === "number" ? version : S.slot.version };
    }
  }
  function pageState() {
    const w = S.welcome || {};
    const st = S.state || {};
    const r = S.robot || {};
    if (w.error || (S.robot && S.robot.error)) return "error";
    if (!S.ready) return "starting";
    if (S.slot.instruction) {
      // done only once the robot has stepped under this very instruction (its version)
      return r.version === S.slot.version && r.success ? "done" : "acting";
    }
    if (S.slot.stopped) return "stopped";
    if (st.waiting) return "pending";
    if (st.pending && st.pending.length) return "reading";
    return "idle";
  }
  const HEADLINE = {
    error: ["Robot", "cannot start (see the message below)"],
    starting: ["Robot", "starting\u2026"],
    pending: ["Robot", "waiting for your YES"],
    stopped: ["Robot", "the robot holds still"],
    done: ["Robot did (task done \u2713)", null],
    acting: ["Robot is doing", null],
    reading: ["Robot", "waiting for a command (reading your signs)"],
    idle: ["Robot", "waiting for a command"],
  };
  const DATA_STATE = { acting: "running", done: "done", stopped: "stopped" };
  function renderPage() {
    const name = pageState();
    S.page = name;
    $("now").dataset.state = name;
    const [label, text] = HEADLINE[name];
    $("instruction-label").textContent = label;
    const ins = $("instruction");
    ins.textContent = text === null ? S.slot.instruction : text;
    ins.dataset.state = DATA_STATE[name] || "idle";
    const st = S.state || {};
    const p = $("pending");
    if (st.waiting) {
      p.textContent = st.waiting + " \u2014 YES to run, NO to discard";
      p.dataset.state = "waiting";
    } else if (st.pending && st.pending.length) {
      p.textContent = st.pending.join(" ") + " \u2026 (not a whole command yet)";
      p.dataset.state = "partial";
    } else {
      p.textContent = "\u2014";
      p.dataset.state = "none";
    }
    renderRobotNote(name);
    updateButtons();
  }
  const NOTE = {
    error: "error", starting: "starting", pending: "idle, waiting for YES",
    stopped: "STOPPED \u2014 holding still", done: "task done \u2713", acting: "acting",
    reading: "idle, waiting for a command", idle: "idle, waiting for a command",
  };
  function renderRobotNote(name) {
    const r = S.robot;
    if (!r || !r.ready) {
      $("robot-mode").textContent = r && r.error ? "(error: " + r.error + ")" : "(starting)";
      return;
    }
    let word = NOTE[name];
    if (r.mode === "wait") word = "settling";
    else if (name === "stopped" && r.mode === "act") word = "STOPPING";
    else if (r.mode === "fault-hold") word = "policy fault \u2014 holding still" +
      (r.last_fault ? ": " + r.last_fault : "");
    $("robot-mode").textContent = "(step " + r.step + ": " + word + ")";
  }
  const ENDS_COMMAND = { YES: 1, NO: 1, STOP: 1 };
  function renderState(st) {
    S.state = st;
    updateSlot(st.instruction, st.stopped, st.version);
    const list = $("glosses");
    const gl = st.glosses || [];
    if (gl.length !== S.glossCount || list.childNodes.length !== gl.length) {
      list.textContent = "";
      gl.forEach((g) => {
        const li = document.createElement("li");
        li.textContent = g.gloss;
        const cls = [];
        if (g.typed) cls.push("typed");
        if (ENDS_COMMAND[g.gloss]) cls.push("ends"); // a gap after each command's last sign
        li.className = cls.join(" ");
        list.appendChild(li);
      });
      S.glossCount = gl.length;
    }
    renderPage();
  }
  function updateButtons() {
    const st = S.state || {};
    // YES only for a whole command; NO also discards the signs of an incomplete one
    $("yes").disabled = !(S.ready && st.waiting);
    $("no").disabled = !(S.ready && (st.waiting || (st.pending && st.pending.length)));
    $("stop").disabled = false; // STOP is never disabled
  }
  function handleEvents(evs) {
    evs.forEach((e) => {
      S.events.push(e);
      if (S.events.length > 200) S.events.shift();
      switch (e.event) {
        case "CommandPending":
          announce("Command ready: " + e.instruction + ". Sign YES or press Y to run it; N to discard.", true);
          break;
        case "InstructionConfirmed":
          announce("Robot now: " + e.instruction, true);
          showTypedError("");
          break;
        case "Stop":
          announce("Stopped. The robot holds still.", true);
          break;
        case "Rejected":
          announce("Not a command: " + (e.reason || ""), true);
          break;
        case "Discarded":
          if ((e.reason || "").indexOf("false start") === 0) {
            // a lone action sign abandoned at once for another: the command before it goes on
            announce("Dropped " + (e.glosses || []).join(" ") + " (" + e.reason + ").", false);
          } else {
            announce("Discarded " + (e.glosses || []).join(" ") + ".", false);
          }
          break;
        case "Expired":
          announce("Dropped " + (e.glosses || []).join(" ") + ": " + (e.reason || ""), false);
          break;
        case "SceneReset":
          announce("Scene reset. The robot waits for a command.", true);
          showTypedError("");
          showError("");
          break;
        default:
          break;
      }
    });
  }
  function renderProbs(top) {
    const ol = $("probs");
    ol.textContent = "";
    top.forEach(([g, p]) => {
      const li = document.createElement("li");
      const name = document.createElement("span");
      name.textContent = g;
      const bar = document.createElement("span");
      bar.className = "bar";
      const fill = document.createElement("span");
      fill.style.width = Math.round(p * 100) + "%";
      bar.appendChild(fill);
      const pct = document.createElement("span");
      pct.className = "pct";
      pct.textContent = Math.round(p * 100) + "%";
      li.append(name, bar, pct);
      ol.appendChild(li);
    });
  }
  function renderRobot(m) {
    S.robot = m;
    if (m.ready) updateSlot(m.instruction, m.stopped, m.version);
    renderPage();
  }
  function onBinary(buf) {
    const b = new Uint8Array(buf);
    if (b.length < 2 || b[0] !== 2) return;
    const blob = new Blob([b.subarray(1)], { type: "image/jpeg" });
    const url = URL.createObjectURL(blob);
    const img = $("robot");
    const old = S.robotUrl;
    img.onload = () => { if (old) URL.revokeObjectURL(old); };
    img.src = url;
    S.robotUrl = url;
  }

  // ------------------------------------------------------------------ landmarks overlay
  function drawHands() {
    const c = $("overlay");
    const v = $("video");
    const w = v.videoWidth || 640, h = v.videoHeight || 480;
    if (c.width !== w || c.height !== h) { c.width = w; c.height = h; }
    const g = c.getContext("2d");
    g.clearRect(0, 0, w, h);
    if (!S.lastHands) return;
    S.lastHands.forEach((pts, slot) => {
      if (!pts) return;
      g.lineWidth = Math.max(3, w / 160);
      g.strokeStyle = slot === 0 ? "#ffd400" : "#00e5ff";
      g.setLineDash(slot === 0 ? [] : [w / 80, w / 160]); // left solid, right dashed
      g.beginPath();
      HAND.forEach(([a, b]) => {
        g.moveTo(pts[a][0] * w, pts[a][1] * h);
        g.lineTo(pts[b][0] * w, pts[b][1] * h);
      });
      g.stroke();
      g.setLineDash([]);
      g.fillStyle = "#ffffff";
      pts.forEach(([x, y]) => {
        g.beginPath();
        g.arc(x * w, y * h, Math.max(3, w / 200), 0, 2 * Math.PI);
        g.fill();
      });
    });
  }
  setInterval(() => {
    if (S.lastHands && performance.now() - S.lastHandsAt > 600) { S.lastHands = null; drawHands(); }
  }, 300);

  // ------------------------------------------------------------------ camera -> frames
  let canvas = null, ctx = null;
  function target(w, h) {
    const s = Math.min(1, MAX_SIDE_W / w, MAX_SIDE_H / h);
    return [Math.max(16, Math.round(w * s / 2) * 2), Math.max(16, Math.round(h * s / 2) * 2)];
  }
  async function encode(source, w, h) {
    const [tw, th] = target(w, h);
    if (!canvas || canvas.width !== tw || canvas.height !== th) {
      canvas = typeof OffscreenCanvas !== "undefined" ? new OffscreenCanvas(tw, th)
        : Object.assign(document.createElement("canvas"), { width: tw, height: th });
      ctx = canvas.getContext("2d");
    }
    ctx.drawImage(source, 0, 0, tw, th);
    if (canvas.convertToBlob) return canvas.convertToBlob({ type: "image/jpeg", quality: JPEG_QUALITY });
    return new Promise((res) => canvas.toBlob(res, "image/jpeg", JPEG_QUALITY));
  }
  function canSend() {
    return S.ready && S.ws && S.ws.readyState === WebSocket.OPEN && S.inFlight < S.maxInFlight &&
      S.ws.bufferedAmount < 4 * 1024 * 1024;
  }
  async function sendFrame(source, w, h, tMs) {
    const blob = await encode(source, w, h);
    if (!blob || !S.ws || S.ws.readyState !== WebSocket.OPEN) return;
    const head = new ArrayBuffer(13);
    const dv = new DataView(head);
    const seq = (S.seq = (S.seq + 1) >>> 0);
    dv.setUint8(0, 1);
    dv.setUint32(1, seq, true);
    dv.setFloat64(5, tMs, true);
    S.ws.send(new Blob([head, blob]));
    S.sent++;
    S.frameTimes.push(performance.now());
    if (S.frameTimes.length > 60) S.frameTimes.shift();
  }

  async function pumpTrack(track) {
    // Every camera frame with its capture timestamp (Chromium); frames we can't send are dropped.
    const proc = new MediaStreamTrackProcessor({ track: track, maxBufferSize: 2 });
    const reader = proc.readable.getReader();
    for (;;) {
      const { value: frame, done } = await reader.read();
      if (done) return;
      try {
        if (canSend()) {
          S.inFlight++;
          await sendFrame(frame, frame.displayWidth, frame.displayHeight, frame.timestamp / 1000);
        } else if (S.ready) {
          S.dropped++;
        }
      } catch (e) {
        S.inFlight = Math.max(0, S.inFlight - 1);
      } finally {
        frame.close();
      }
    }
  }
  function pumpVideo(video) {
    // Fallback: one callback per presented video frame (or a timer where that is missing).
    const tick = async (now, meta) => {
      try {
        if (canSend() && video.videoWidth) {
          S.inFlight++;
          const t = meta && meta.mediaTime !== undefined ? meta.mediaTime * 1000 : performance.now();
          await sendFrame(video, video.videoWidth, video.videoHeight, t);
        } else if (S.ready) {
          S.dropped++;
        }
      } catch (e) {
        S.inFlight = Math.max(0, S.inFlight - 1);
      }
      schedule();
    };
    const schedule = () => {
      if (video.requestVideoFrameCallback) video.requestVideoFrameCallback(tick);
      else setTimeout(() => tick(performance.now(), null), 66);
    };
    schedule();
  }
  async function startCamera() {
    const video = $("video");
    if (!navigator.mediaDevices || !navigator.mediaDevices.getUserMedia) {
      $("cam-note").textContent = "(no camera API: open the page over http://127.0.0.1 or https)";
      return;
    }
    try {
      const stream = await navigator.mediaDevices.getUserMedia({
        audio: false,
        video: { width: { ideal: 640 }, height: { ideal: 480 }, frameRate: { ideal: 30 } },
      });
      video.srcObject = stream;
      await video.play().catch(() => {});
      const track = stream.getVideoTracks()[0];
      const st = track.getSettings ? track.getSettings() : {};
      $("cam-note").textContent = "(" + (st.width || "?") + "\u00d7" + (st.height || "?") + " @ " +
        (st.frameRate ? Math.round(st.frameRate) : "?") + " fps)";
      if (typeof MediaStreamTrackProcessor !== "undefined") {
        // The preview keeps the original track; the processor reads a clone.
        pumpTrack(track.clone());
      } else {
        pumpVideo(video);
      }
    } catch (e) {
      $("cam-note").textContent = "(camera unavailable: " + e.name + ")";
      showError("No camera: " + e.message + ". You can still type signs below.");
    }
  }

  // ------------------------------------------------------------------ controls
  function stop() {
    send({ type: "stop" });
    // shown at once; the server's reply (a newer slot version) confirms it
    S.slot = { instruction: null, stopped: true, version: S.slot.version };
    renderPage();
    announce("STOP sent.", true);
  }
  function yes() { if (!$("yes").disabled) send({ type: "yes" }); }
  function no() { if (!$("no").disabled) send({ type: "no" }); }
  function reset() {
    // the old mistakes go with the click: the page can show "idle" (from the robot's status)
    // before the reset's own reply arrives
    showTypedError("");
    showError("");
    send({ type: "reset" });
  }
  $("stop").addEventListener("click", stop);
  $("yes").addEventListener("click", yes);
  $("no").addEventListener("click", no);
  $("reset").addEventListener("click", reset);
  $("mirror").addEventListener("change", (e) => {
    $("stage").classList.toggle("mirrored", e.target.checked);
  });
  $("lefty").addEventListener("change", (e) => {
    if (!send({ type: "hand", left: e.target.checked })) e.target.checked = !e.target.checked;
  });
  $("typed-form").addEventListener("submit", (e) => {
    e.preventDefault();
    const v = $("typed").value.trim().toUpperCase();
    if (!v) return;
    if (v === "STOP") stop(); else send({ type: "gloss", gloss: v });
    $("typed").value = "";
  });
  const isTyping = (t) => t && (t.tagName === "INPUT" && t.type !== "checkbox" ||
    t.tagName === "TEXTAREA" || t.isContentEditable);
  const isActivatable = (t) => t && (t.tagName === "BUTTON" || t.tagName === "A" ||
    t.tagName === "SUMMARY" || t.tagName === "INPUT");
  window.addEventListener("keydown", (e) => {
    if (e.key === "Escape") { e.preventDefault(); stop(); return; }
    if (e.ctrlKey || e.altKey || e.metaKey || isTyping(e.target)) return;
    if (e.key === " " || e.code === "Space") {
      e.preventDefault(); // Space is STOP everywhere, never "click the focused button"
      if (!e.repeat) stop();
      return;
    }
    if (e.repeat) return;
    const k = e.key.toLowerCase();
    if (k === "y") { e.preventDefault(); yes(); }
    else if (k === "n") { e.preventDefault(); no(); }
    else if (k === "r") { e.preventDefault(); reset(); }
    else if (e.key === "Enter" && !isActivatable(e.target)) { e.preventDefault(); yes(); }
  }, true);
  window.addEventListener("keyup", (e) => {
    if ((e.key === " " || e.code === "Space") && !isTyping(e.target)) e.preventDefault();
  }, true);

  setInterval(() => {
    const ft = S.frameTimes;
    const fps = ft.length > 1 ? (ft.length - 1) * 1000 / (ft[ft.length - 1] - ft[0]) : 0;
    $("stats").textContent = "frames sent " + S.sent + ", answered " + S.acked + ", dropped " +
      S.dropped + ", " + fps.toFixed(1) + " fps, server " + S.serverMs + " ms/frame";
    send({ type: "ping", t: performance.now() });
  }, 1000);

  connect();
  if (params.get("camera") === "off") {
    $("cam-note").textContent = "(camera off: type signs below)";
  } else {
    startCamera();
  }
})();
