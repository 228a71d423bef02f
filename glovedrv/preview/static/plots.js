// glovedrv live view: joint-angle plots over the last seconds (one strip per finger, four joints each).
"use strict";

const JOINT_COLOURS = ["#ff6b6b", "#ffd93d", "#6bcBff", "#b98cff"];

class AnglePlots {
  constructor(canvas, seconds) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.seconds = seconds;
    this.samples = []; // {t, a: [5][4] degrees, present}
    this.renders = 0;
    this._pending = false;
    this.lo = -40; this.hi = 120;
  }

  add(t, angles, present) {
    this.samples.push({ t: t, a: angles, present: present });
    const t0 = t - this.seconds;
    while (this.samples.length && (this.samples[0].t < t0 || this.samples[0].t > t)) this.samples.shift();
    if (this._pending) return;
    this._pending = true;
    requestAnimationFrame(() => { this._pending = false; this.draw(); });
  }

  draw() {
    const c = this.ctx, w = this.canvas.width, h = this.canvas.height, n = this.samples.length;
    c.clearRect(0, 0, w, h);
    if (!n) return;
    const left = 58, strip = h / 5, tEnd = this.samples[n - 1].t, tStart = tEnd - this.seconds;
    const X = (t) => left + (w - left - 6) * (t - tStart) / this.seconds;
    for (let f = 0; f < 5; f++) {
      const top = f * strip, Y = (v) => top + strip - 3 - (strip - 6) * (v - this.lo) / (this.hi - this.lo);
      c.fillStyle = "#9fb0c0"; c.font = "12px sans-serif"; c.fillText(window.FINGER_ORDER[f], 4, top + strip / 2 + 4);
      c.strokeStyle = "#2a3038"; c.lineWidth = 1;
      [0, 45, 90].forEach((v) => { c.beginPath(); c.moveTo(left, Y(v)); c.lineTo(w, Y(v)); c.stroke(); });
      c.fillStyle = "#556"; c.font = "10px sans-serif";
      [0, 90].forEach((v) => c.fillText(String(v), left - 18, Y(v) + 3));
      for (let i = 0; i < n; i++) {  // hand lost: shaded
        if (!this.samples[i].present) {
          c.fillStyle = "rgba(165, 36, 36, 0.25)";
          const x0 = X(this.samples[i].t), x1 = i + 1 < n ? X(this.samples[i + 1].t) : x0 + 2;
          c.fillRect(x0, top, Math.max(1, x1 - x0), strip);
        }
      }
      for (let j = 0; j < 4; j++) {
        c.beginPath();
        for (let i = 0; i < n; i++) {
          const s = this.samples[i], x = X(s.t), y = Y(s.a[f][j]);
          i ? c.lineTo(x, y) : c.moveTo(x, y);
        }
        c.strokeStyle = JOINT_COLOURS[j]; c.lineWidth = 1.5; c.stroke();
      }
    }
    this.renders += 1;
  }
}
window.AnglePlots = AnglePlots;
window.JOINT_COLOURS = JOINT_COLOURS;
