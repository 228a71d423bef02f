// glovedrv live view: reads the state stream (/events), fills the panels, posts clicks on the image.
"use strict";

(function () {
  const $ = (id) => document.getElementById(id);
  const view = new window.Hand3D($("hand3d"));
  const plots = new window.AnglePlots($("plots"), 10);
  const page = { states: 0, lastSeq: -1, mode: null, selectedFinger: null, clicks: 0, view: view, plots: plots };
  window.glovedrv = page; // for people poking at the page (and the browser test)
  view.draw();

  const fmt = (v, d) => (v === null || v === undefined || Number.isNaN(v) ? "-" : Number(v).toFixed(d));
  const text = (id, s) => { const e = $(id); if (e.textContent !== s) e.textContent = s; };

  // legend of the plots: the joint names (thumb / long fingers)
  $("legend").innerHTML = ["cm_palmar / mp_flex", "cm_radial / mp_abd", "mp / pip", "ip / dip"]
    .map((n, j) => `<span style="color:${window.JOINT_COLOURS[j]}">&#9644; ${n}</span>`).join("");

  function fingerRows(est) {
    const body = $("fingers").tBodies[0];
    window.FINGER_ORDER.forEach((f, i) => {
      let row = body.rows[i];
      if (!row) {
        row = body.insertRow();
        row.innerHTML = `<td style="color:${window.FINGER_RGB[f]}">${f}</td><td></td><td></td><td></td>` +
          "<td></td><td></td><td></td><td></td>";
      }
      const st = est.fingers[f], ang = est.angles_deg[f], joints = Object.keys(ang);
      const v = st.view || "-";
      row.cells[1].textContent = v;
      row.cells[1].className = v === "seen" ? "seen" : v === "hidden" ? "hidden" : v === "out of view" ? "out" : "";
      row.cells[2].textContent = st.source;
      row.cells[3].textContent = fmt(st.confidence, 2);
      joints.forEach((j, k) => {
        const cell = row.cells[4 + k];
        cell.dataset.finger = f; cell.dataset.joint = j; cell.title = j;
        cell.textContent = fmt(ang[j], 1);
      });
    });
  }

  function sinkRows(sinks) {
    const body = $("sinks").tBodies[0];
    while (body.rows.length > sinks.length) body.deleteRow(-1);
    sinks.forEach((s, i) => {
      const row = body.rows[i] || body.insertRow();
      const lat = s.latency_ms;
      row.innerHTML = `<td></td><td>${s.state}</td><td>${s.sent}</td>` +
        `<td>${lat ? fmt(lat.p50, 2) + " / " + fmt(lat.p99, 2) : "-"}</td>`;
      row.cells[0].textContent = s.name;
    });
    if (!sinks.length) { const r = body.insertRow(); r.innerHTML = "<td colspan=4>none</td>"; }
  }

  function daemonState(s) {
    const est = s.estimate;
    text("seq", String(est.seq));
    const badge = $("hand-badge");
    badge.textContent = est.hand_present ? `${est.hand} hand present` : "hand lost";
    badge.className = "badge " + (est.hand_present ? "present" : "lost");
    text("profile", s.profile || "-");
    fingerRows(est);
    const angles = window.FINGER_ORDER.map((f) => Object.values(est.angles_deg[f]));
    plots.add(est.t, angles, est.hand_present);
    if (est.joints_mm) view.update(est.joints_mm, s.model);
    const st = s.stats || {};
    text("fps", fmt(st.fps, 1));
    text("lat50", st.latency_ms ? fmt(st.latency_ms.p50, 2) : "-");
    text("lat99", st.latency_ms ? fmt(st.latency_ms.p99, 2) : "-");
    text("source", st.source || "-");
    if (st.sinks) sinkRows(st.sinks);
    page.lastSeq = est.seq;
  }

  function setupState(s) {
    text("prompt", s.prompt || "");
    text("seq", String(s.seq));
    text("profile", s.profile || "-");
    const checks = $("checks"), key = JSON.stringify(s.checks || []);
    if (checks.dataset.key !== key) {  // rebuilt only when it changes
      checks.dataset.key = key;
      checks.innerHTML = "";
      (s.checks || []).forEach((c) => {
        const li = document.createElement("li");
        li.className = c.ok ? "ok" : "bad";
        li.textContent = c.text;
        checks.appendChild(li);
      });
    }
    const pick = s.pick;
    $("pick").hidden = !pick;
    if (pick) {
      if (!page.selectedFinger || !pick.fingers.includes(page.selectedFinger)) page.selectedFinger = pick.current;
      page.pick = pick;
      const box = $("pick-buttons");
      if (box.dataset.key !== pick.fingers.join()) {
        box.dataset.key = pick.fingers.join();
        box.innerHTML = "";
        pick.fingers.forEach((f) => {
          const b = document.createElement("button");
          b.type = "button"; b.textContent = f; b.dataset.finger = f;
          b.onclick = () => { page.selectedFinger = f; paintButtons(); };
          box.appendChild(b);
        });
      }
      paintButtons();
    }
    page.lastSeq = s.seq;
  }

  function paintButtons() {
    const pick = page.pick;
    $("pick-buttons").querySelectorAll("button").forEach((b) => {
      const f = b.dataset.finger, col = pick.picked && pick.picked[f];
      b.classList.toggle("picked", !!col);
      b.classList.toggle("sel", f === page.selectedFinger);
      b.style.background = col ? `rgb(${col[2]},${col[1]},${col[0]})` : "";
      b.style.color = col ? "#000" : "";
    });
  }

  function onState(s) {
    page.states += 1;
    if (s.mode !== page.mode) {
      page.mode = s.mode;
      $("setup").hidden = s.mode !== "setup";
      document.querySelectorAll(".hand, .plots, .sinks, .daemon-only").forEach((e) => { e.hidden = s.mode === "setup"; });
      if (s.mode === "setup") { $("hand-badge").textContent = "setup"; $("hand-badge").className = "badge on"; }
    }
    if (s.image) text("image-info", `${s.image.width}x${s.image.height}, frame ${s.image.seq}`);
    if (s.mode === "setup") setupState(s); else if (s.estimate) daemonState(s);
  }

  function post(body) {
    return fetch("/click", { method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body) })
      .then(() => { page.clicks += 1; });
  }

  $("camera").addEventListener("click", (e) => {
    if (page.mode !== "setup") return;
    const img = e.currentTarget, r = img.getBoundingClientRect();
    const x = (e.clientX - r.left) * img.naturalWidth / r.width, y = (e.clientY - r.top) * img.naturalHeight / r.height;
    post({ x: x, y: y, finger: page.selectedFinger });
  });
  $("done").addEventListener("click", () => post({ action: "done" }));

  const conn = $("conn");
  const es = new EventSource("/events");
  let lost = false;
  es.onopen = () => {
    conn.textContent = "live"; conn.className = "badge on";
    if (lost) $("camera").src = "/stream.mjpg?" + Date.now();  // the server is back (e.g. setup's next step)
    lost = false;
  };
  es.onerror = () => { conn.textContent = "disconnected"; conn.className = "badge off"; lost = true; };
  es.onmessage = (e) => onState(JSON.parse(e.data));
})();
