// The Nichols chart's moving layer -- what a controller edit moves: the templates placed at L0,
// L0 itself, its frequency marks, the design-frequency markers -- drawn on a <canvas> over the
// Plotly plot area while the user edits.
//
// Why: a Plotly.restyle of even a few traces recomputes and redraws every trace of the chart
// (60-80 traces, 40-60 thousand points with the shaded bounds): 90-130 ms per edit in Chromium's
// software rendering (benchmarks/bench_frontend.py, quiet box), where the target is 16 ms. A
// canvas polyline of the same points takes 1-3 ms. The Plotly traces catch up once the edits
// pause (hover, the legend and exports read them); until then their stale SVG groups are hidden
// so one curve shows, not two.

/** A canvas laid over `gd`'s plot area; `draw(layer)` paints one state, `clear()` removes it. */
export class MovingLayer {
  constructor(gd, wrap) {
    this.gd = gd;
    this.wrap = wrap; // position: relative, holds gd and the canvas
    this.canvas = document.createElement("canvas");
    this.canvas.className = "moving-layer";
    Object.assign(this.canvas.style, { position: "absolute", pointerEvents: "none", display: "none" });
    wrap.append(this.canvas);
    this.active = false;
    this.hidden = [];
  }

  /** Paint `layer` ({templates: [{x, y, color}], nominals, L0, marks, design}) in data units. */
  draw(layer) {
    const fl = this.gd._fullLayout;
    if (!fl || !fl.xaxis || !fl.xaxis.l2p) return false;
    const xa = fl.xaxis;
    const ya = fl.yaxis;
    const g = this.gd.getBoundingClientRect();
    const w = this.wrap.getBoundingClientRect();
    const left = g.left - w.left + xa._offset;
    const top = g.top - w.top + ya._offset;
    const cw = xa._length;
    const ch = ya._length;
    const dpr = window.devicePixelRatio || 1;
    const c = this.canvas;
    if (c.width !== Math.round(cw * dpr) || c.height !== Math.round(ch * dpr)) {
      c.width = Math.round(cw * dpr);
      c.height = Math.round(ch * dpr);
    }
    Object.assign(c.style, { left: `${left}px`, top: `${top}px`, width: `${cw}px`, height: `${ch}px`, display: "block" });
    const ctx = c.getContext("2d");
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.clearRect(0, 0, cw, ch);
    const px = (x) => xa.l2p(x);
    const py = (y) => ya.l2p(y);
    const path = (xs, ys) => {
      ctx.beginPath();
      let pen = false;
      for (let i = 0; i < xs.length; i++) {
        if (xs[i] === null || ys[i] === null) { pen = false; continue; }
        if (pen) ctx.lineTo(px(xs[i]), py(ys[i])); else ctx.moveTo(px(xs[i]), py(ys[i]));
        pen = true;
      }
    };
    for (const t of layer.templates) { // lightly filled outlines, as the Plotly traces draw them
      path(t.x, t.y);
      ctx.fillStyle = t.fill;
      ctx.fill();
      ctx.strokeStyle = t.color;
      ctx.lineWidth = 1;
      ctx.stroke();
    }
    ctx.lineWidth = 2;
    for (const n of layer.nominals) dot(ctx, px(n.x), py(n.y), 3.5, "#fff", n.color);
    path(layer.L0.x, layer.L0.y);
    ctx.strokeStyle = "#111";
    ctx.lineWidth = 2.2;
    ctx.stroke();
    ctx.font = "10px sans-serif";
    ctx.textAlign = "right";
    ctx.textBaseline = "top";
    layer.marks.x.forEach((x, i) => {
      dot(ctx, px(x), py(layer.marks.y[i]), 2.5, "#111", null);
      ctx.fillStyle = "#333";
      ctx.fillText(layer.marks.text[i], px(x) - 3, py(layer.marks.y[i]) + 3);
    });
    ctx.font = "12px sans-serif";
    ctx.textAlign = "left";
    ctx.textBaseline = "bottom";
    const d = layer.design;
    d.x.forEach((x, i) => {
      diamond(ctx, px(x), py(d.y[i]), 6.5, d.color[i], d.line[i]);
      ctx.fillStyle = "#444";
      ctx.fillText(d.text[i], px(x) + 6, py(d.y[i]) - 5);
    });
    this.active = true;
    return true;
  }

  /** Hide the SVG groups of Plotly traces `indices` (stale while the canvas shows their state). */
  hideTraces(indices) {
    const want = new Set(indices);
    this.showTraces();
    for (const el of this.gd.querySelectorAll("g.trace")) {
      const cd = el.__data__;
      const tr = cd && cd[0] && cd[0].trace;
      if (tr && want.has(tr.index)) {
        el.style.visibility = "hidden";
        this.hidden.push(el);
      }
    }
  }

  showTraces() {
    for (const el of this.hidden) el.style.visibility = "";
    this.hidden = [];
  }

  clear() {
    this.canvas.style.display = "none";
    this.active = false;
    this.showTraces();
  }
}

function dot(ctx, x, y, r, fill, stroke) {
  ctx.beginPath();
  ctx.arc(x, y, r, 0, 2 * Math.PI);
  ctx.fillStyle = fill;
  ctx.fill();
  if (stroke) {
    ctx.strokeStyle = stroke;
    ctx.stroke();
  }
}

function diamond(ctx, x, y, r, fill, stroke) {
  ctx.beginPath();
  ctx.moveTo(x, y - r);
  ctx.lineTo(x + r, y);
  ctx.lineTo(x, y + r);
  ctx.lineTo(x - r, y);
  ctx.closePath();
  ctx.fillStyle = fill;
  ctx.fill();
  ctx.strokeStyle = stroke;
  ctx.lineWidth = 2;
  ctx.stroke();
}
