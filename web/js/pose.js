// A simple drawing of the device: the limb as three links from the hip (the model's planar
// chain, x forward, y up), with the set-point pose dashed; the BWS unit as rope and chair.

const DEFAULT_LINKS_M = [0.31, 0.305, 0.19];

export class PoseView {
  constructor(canvas, device, linksM = DEFAULT_LINKS_M) {
    this.canvas = canvas;
    this.device = device;
    this.links = linksM;
    this.q = null;
    this.qSet = null;
    this.x = null;
    this.xSet = null;
  }

  update(values) {
    Object.assign(this, values);
  }

  draw() {
    const c = this.canvas;
    const ctx = c.getContext('2d');
    const ratio = window.devicePixelRatio || 1;
    const w = c.clientWidth;
    const hgt = c.clientHeight;
    if (c.width !== Math.round(w * ratio)) {
      c.width = Math.round(w * ratio);
      c.height = Math.round(hgt * ratio);
    }
    ctx.setTransform(ratio, 0, 0, ratio, 0, 0);
    ctx.clearRect(0, 0, w, hgt);
    if (this.device === 'bws') this.drawBws(ctx, w, hgt);
    else this.drawLimb(ctx, w, hgt);
  }

  drawLimb(ctx, w, hgt) {
    const reach = this.links.reduce((a, b) => a + b, 0);
    const scale = (Math.min(w, hgt) * 0.45) / reach;
    const origin = [w / 2, hgt / 2];
    const chain = (q) => {
      const points = [origin];
      let phi = 0;
      let [x, y] = origin;
      for (let i = 0; i < 3; i++) {
        phi += q[i];
        x += this.links[i] * scale * Math.cos(phi);
        y -= this.links[i] * scale * Math.sin(phi);
        points.push([x, y]);
      }
      return points;
    };
    ctx.fillStyle = '#555';
    ctx.fillRect(origin[0] - 40, origin[1] - 14, 40, 8);
    if (this.qSet && this.qSet.every(Number.isFinite)) {
      stroke(ctx, chain(this.qSet), '#999', 4, [8, 6]);
    }
    if (this.q && this.q.every(Number.isFinite)) {
      const points = chain(this.q);
      stroke(ctx, points, '#1f6fd1', 8, []);
      ctx.fillStyle = '#0b2d57';
      for (const [x, y] of points) {
        ctx.beginPath();
        ctx.arc(x, y, 7, 0, 2 * Math.PI);
        ctx.fill();
      }
    }
  }

  drawBws(ctx, w, hgt) {
    // Chair travel is a few millimetres: drawn 20x, as in the Rerun view.
    const scale = 20 * (hgt * 0.6);
    const top = 20;
    const rest = hgt * 0.6;
    const chairY = (x) => top + rest - x * scale;
    ctx.fillStyle = '#555';
    ctx.fillRect(w / 2 - 50, top - 12, 100, 10);
    if (Number.isFinite(this.xSet)) {
      stroke(ctx, [[w / 2 - 70, chairY(this.xSet)], [w / 2 + 70, chairY(this.xSet)]], '#999', 3, [8, 6]);
    }
    if (Number.isFinite(this.x)) {
      const y = chairY(this.x);
      stroke(ctx, [[w / 2, top], [w / 2, y]], '#333', 3, []);
      ctx.fillStyle = '#1f6fd1';
      ctx.fillRect(w / 2 - 60, y, 120, 24);
    }
  }
}

function stroke(ctx, points, colour, width, dash) {
  ctx.strokeStyle = colour;
  ctx.lineWidth = width;
  ctx.lineCap = 'round';
  ctx.lineJoin = 'round';
  ctx.setLineDash(dash);
  ctx.beginPath();
  points.forEach(([x, y], i) => (i ? ctx.lineTo(x, y) : ctx.moveTo(x, y)));
  ctx.stroke();
  ctx.setLineDash([]);
}
