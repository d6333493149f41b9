// An on-screen joystick: drag the knob; x and y in [-1, 1] (y up), 0 when released.

export class Joystick {
  constructor(pad, knob) {
    this.pad = pad;
    this.knob = knob;
    this.x = 0;
    this.y = 0;
    this.active = false;
    pad.addEventListener("pointerdown", (e) => {
      this.active = true;
      pad.setPointerCapture(e.pointerId);
      pad.classList.add("active");
      this.move(e);
    });
    pad.addEventListener("pointermove", (e) => this.active && this.move(e));
    const end = () => {
      this.active = false;
      this.x = this.y = 0;
      pad.classList.remove("active");
      this.knob.style.transform = "";
    };
    pad.addEventListener("pointerup", end);
    pad.addEventListener("pointercancel", end);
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
