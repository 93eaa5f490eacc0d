// Live plots: a fixed-size ring per plot (10 s at 30 Hz), redrawn at most once per animation
// frame. Nothing grows with time, so an hour-long session draws as fast as the first minute.

export const WINDOW_S = 10;

export class LivePlot {
  constructor(el, title, series, { capacity = 300, height = 170 } = {}) {
    this.cap = capacity;
    this.n = 0;
    this.head = 0;
    this.cols = [new Float64Array(capacity), ...series.map(() => new Float64Array(capacity))];
    this.dirty = false;
    const opts = {
      title, width: Math.max(320, el.clientWidth || 360), height,
      scales: { x: { time: false } },
      axes: [{ label: "t (s)" }, {}],
      legend: { live: false },
      series: [{}, ...series.map((s) => ({ label: s.label, stroke: s.color, width: 1.5 }))],
    };
    this.plot = new uPlot(opts, this.ordered(), el);
    new ResizeObserver(() => this.plot.setSize({ width: Math.max(320, el.clientWidth), height })).observe(el);
  }

  push(t, values) {
    const i = this.head;
    this.cols[0][i] = t;
    for (let k = 0; k < values.length; k++) this.cols[k + 1][i] = values[k] ?? NaN;
    this.head = (i + 1) % this.cap;
    this.n = Math.min(this.n + 1, this.cap);
    this.dirty = true;
  }

  clear() { this.n = 0; this.head = 0; this.dirty = true; }

  ordered() {
    const start = (this.head - this.n + this.cap) % this.cap;
    return this.cols.map((c) => {
      const out = new Array(this.n);
      for (let j = 0; j < this.n; j++) {
        const v = c[(start + j) % this.cap];
        out[j] = Number.isNaN(v) ? null : v;
      }
      return out;
    });
  }

  draw() {
    if (!this.dirty) return;
    this.dirty = false;
    this.plot.setData(this.ordered());
  }
}
