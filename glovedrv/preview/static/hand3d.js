// glovedrv live view: the estimated hand in 3D, drawn on a 2D canvas (no libraries).
// Points are in the hand frame, mm: origin at the back-of-hand marker, +y toward the middle
// finger, +z out of the back of the hand. Drag to rotate, wheel to zoom.
"use strict";

const FINGER_RGB = { thumb: "#ff00ff", index: "#00c800", middle: "#003cff", ring: "#00ffff", little: "#ffe600" };
const FINGER_ORDER = ["thumb", "index", "middle", "ring", "little"];

class Hand3D {
  constructor(canvas) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.yaw = -0.5;    // radians about the view's vertical axis
    this.pitch = -0.45; // radians about the view's horizontal axis
    this.zoom = 1.0;
    this.joints = null; // [5][4][3]
    this.model = null;  // {palm_mm: [[x, y]], back_z_mm, side}
    this.renders = 0;
    this._pending = false;
    let drag = null;
    canvas.addEventListener("pointerdown", (e) => { drag = [e.clientX, e.clientY]; canvas.setPointerCapture(e.pointerId); });
    canvas.addEventListener("pointerup", () => { drag = null; });
    canvas.addEventListener("pointermove", (e) => {
      if (!drag) return;
      this.yaw += (e.clientX - drag[0]) * 0.01;
      this.pitch = Math.max(-1.55, Math.min(1.55, this.pitch + (e.clientY - drag[1]) * 0.01));
      drag = [e.clientX, e.clientY];
      this.request();
    });
    canvas.addEventListener("wheel", (e) => {
      e.preventDefault();
      this.zoom = Math.max(0.3, Math.min(4, this.zoom * (e.deltaY < 0 ? 1.1 : 1 / 1.1)));
      this.request();
    }, { passive: false });
  }

  update(joints, model) {
    this.joints = joints;
    if (model) this.model = model;
    this.request();
  }

  request() {
    if (this._pending) return;
    this._pending = true;
    requestAnimationFrame(() => { this._pending = false; this.draw(); });
  }

  // hand frame -> view: centre on the palm, rotate (yaw, then pitch), perspective
  project(p) {
    const x = p[0], y = p[1] - 40, z = p[2];
    const cy = Math.cos(this.yaw), sy = Math.sin(this.yaw);
    const x1 = cy * x + sy * z, z1 = -sy * x + cy * z;
    const cp = Math.cos(this.pitch), sp = Math.sin(this.pitch);
    const y2 = cp * y - sp * z1, z2 = sp * y + cp * z1;
    const w = this.canvas.width, h = this.canvas.height;
    const f = Math.min(w, h) * 2.6 * this.zoom, dist = 450;
    const s = f / (dist - z2);
    return [w / 2 + x1 * s, h / 2 - y2 * s, z2];
  }

  draw() {
    const c = this.ctx, w = this.canvas.width, h = this.canvas.height;
    c.clearRect(0, 0, w, h);
    this._axes();
    if (!this.joints) {
      c.fillStyle = "#778"; c.font = "14px sans-serif"; c.fillText("no estimate yet", 12, 24);
      return;
    }
    const items = [];
    if (this.model && this.model.palm_mm) {
      const z = this.model.back_z_mm || 0;
      const pts = this.model.palm_mm.map((q) => this.project([q[0], q[1], z]));
      items.push({ z: pts.reduce((a, p) => a + p[2], 0) / pts.length - 1e3, draw: () => {
        c.beginPath(); pts.forEach((p, i) => (i ? c.lineTo(p[0], p[1]) : c.moveTo(p[0], p[1]))); c.closePath();
        c.fillStyle = "rgba(210, 170, 140, 0.35)"; c.fill(); c.strokeStyle = "rgba(230, 200, 170, 0.8)"; c.stroke();
      } });
    }
    FINGER_ORDER.forEach((f, i) => {
      const pts = this.joints[i].map((p) => this.project(p));
      for (let k = 0; k < 3; k++) {
        const a = pts[k], b = pts[k + 1];
        items.push({ z: (a[2] + b[2]) / 2, draw: () => {
          c.beginPath(); c.moveTo(a[0], a[1]); c.lineTo(b[0], b[1]);
          c.strokeStyle = FINGER_RGB[f]; c.lineWidth = 7 - k; c.lineCap = "round"; c.stroke();
        } });
      }
      pts.forEach((p, k) => items.push({ z: p[2] + 0.1, draw: () => {
        c.beginPath(); c.arc(p[0], p[1], k === 3 ? 5 : 3.5, 0, 2 * Math.PI);
        c.fillStyle = k === 3 ? FINGER_RGB[f] : "#f4f4f4"; c.fill();
      } }));
    });
    items.sort((a, b) => a.z - b.z).forEach((it) => it.draw());
    c.lineWidth = 1;
    this.renders += 1;
  }

  _axes() {
    const c = this.ctx, o = this.project([0, 40, 0]);
    [["x", [30, 40, 0], "#ff5050"], ["y", [0, 70, 0], "#50ff50"], ["z", [0, 40, 30], "#5080ff"]].forEach(([n, p, col]) => {
      const q = this.project(p);
      c.beginPath(); c.moveTo(o[0], o[1]); c.lineTo(q[0], q[1]); c.strokeStyle = col; c.lineWidth = 1; c.stroke();
      c.fillStyle = col; c.font = "11px sans-serif"; c.fillText(n, q[0] + 2, q[1] - 2);
    });
  }
}
window.Hand3D = Hand3D;
window.FINGER_RGB = FINGER_RGB;
window.FINGER_ORDER = FINGER_ORDER;
