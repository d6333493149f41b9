// An on-screen joystick: drag the knob; x and y in [-1, 1] (y up), 0 when released.
// A pointer lost before its end (cancelled by the browser, its capture taken away) releases
// the stick too, and calls `onlost` so that the page can stop every other input as well.

export class Joystick {
  constructor(pad, knob) {
    this.pad = pad;
    this.knob = knob;
    this.x = 0;
    this.y = 0;
    this.active = false;
    this.pointerId = null;
    this.onlost = null;
    pad.addEventListener("pointerdown", (e) => {
      this.active = true;
      this.pointerId = e.pointerId;
      pad.setPointerCapture(e.pointerId);
      pad.classList.add("active");
      this.move(e);
    });
    pad.addEventListener("pointermove", (e) => this.active && e.pointerId === this.pointerId && this.move(e));
    pad.addEventListener("pointerup", () => this.release());
    // Lost while held (a pointerup releases the capture too, after the stick is released).
    const lost = () => {
      if (!this.active) return;
      this.release();
      if (this.onlost) this.onlost();
    };
    pad.addEventListener("pointercancel", lost);
    pad.addEventListener("lostpointercapture", lost);
  }

  // Back to the centre, whatever the pointer does next: only a new touch moves it again.
  release() {
    const id = this.pointerId;
    this.active = false;
    this.pointerId = null;
    this.x = this.y = 0;
    this.pad.classList.remove("active");
    this.knob.style.transform = "";
    if (id != null && this.pad.hasPointerCapture(id)) this.pad.releasePointerCapture(id);
  }

  move(e) {
    const r = this.pad.getBoundingClientRect();
    const radius = r.width / 2 - 22;
    let dx = e.clientX - (r.left + r.width / 2);
    let dy = e.clientY - (r.top + r.height / 2);
    const d = Math.hypot(dx, dy);
    if (d > radius) {
      dx *= radius / d;
      dy *= radius / d;
    }
    // A small deadzone so a resting finger does not creep the robot.
    const dz = 0.08;
    const nx = dx / radius, ny = -dy / radius;
    this.x = Math.abs(nx) < dz ? 0 : nx;
    this.y = Math.abs(ny) < dz ? 0 : ny;
    this.knob.style.transform = `translate(${dx}px, ${dy}px)`;
  }
}
