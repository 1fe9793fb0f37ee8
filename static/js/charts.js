// Small hand-written SVG charts: bars, a histogram and a line. No library, no innerHTML: every
// label goes in as a text node, so user text (sentence words, user names) stays text.
const SVG_NS = "http://www.w3.org/2000/svg";

function svg(tag, attrs = {}, ...children) {
  const el = document.createElementNS(SVG_NS, tag);
  for (const [key, value] of Object.entries(attrs)) {
    if (value !== undefined && value !== null) el.setAttribute(key, String(value));
  }
  for (const child of children.flat()) {
    if (child === null || child === undefined || child === false) continue;
    el.append(child instanceof Node ? child : document.createTextNode(String(child)));
  }
  return el;
}

function frame(width, height, label) {
  return svg("svg", {
    class: "chart", viewBox: `0 0 ${width} ${height}`, width, height, role: "img",
    "aria-label": label, preserveAspectRatio: "xMinYMin meet",
  }, svg("title", {}, label));
}

const round = (x) => Math.round(x * 10) / 10;

// Ticks: 0, and up to four nice steps to `max`.
function ticks(max, count = 4) {
  if (!(max > 0)) return [0];
  const raw = max / count;
  const power = 10 ** Math.floor(Math.log10(raw));
  const step = [1, 2, 2.5, 5, 10].map((m) => m * power).find((s) => s >= raw) || raw;
  const out = [];
  for (let v = 0; v <= max + step * 1e-9; v += step) out.push(Number(v.toPrecision(6)));
  return out;
}

function defaultFormat(v) {
  if (Number.isInteger(v)) return String(v);
  return Math.abs(v) < 10 ? v.toFixed(2) : v.toFixed(1);
}

// Vertical bars. items: [{label, value, title?}]. Options: max (default the largest value),
// format(value) for the value above each bar, yFormat for axis ticks, height, barWidth, label.
export function barChart(items, { label = "Bar chart", max, format = defaultFormat,
  yFormat = format, height = 180, barWidth = 38, gap = 14, className = "" } = {}) {
  const left = 44, right = 10, top = 18, bottom = 30;
  const top_ = max ?? Math.max(0, ...items.map((d) => d.value));
  const scaleMax = top_ > 0 ? top_ : 1;
  const width = left + right + Math.max(1, items.length) * (barWidth + gap);
  const plotH = height - top - bottom;
  const chart = frame(width, height, label);
  if (className) chart.classList.add(...className.split(" "));
  const axis = svg("g", { class: "axis" });
  for (const t of ticks(scaleMax)) {
    if (t > scaleMax * 1.0001) continue;
    const y = round(top + plotH - (t / scaleMax) * plotH);
    axis.append(svg("line", { x1: left, x2: width - right, y1: y, y2: y, class: "grid" }),
      svg("text", { x: left - 6, y: y + 4, "text-anchor": "end" }, yFormat(t)));
  }
  chart.append(axis);
  const bars = svg("g", { class: "bars" });
  items.forEach((d, i) => {
    const x = left + gap / 2 + i * (barWidth + gap);
    const h = Math.max(0, Math.min(1, d.value / scaleMax)) * plotH;
    const y = top + plotH - h;
    bars.append(svg("g", { class: "bar" },
      svg("rect", { x: round(x), y: round(y), width: barWidth, height: round(h), "data-value": d.value },
        svg("title", {}, d.title ?? `${d.label}: ${format(d.value)}`)),
      svg("text", { x: round(x + barWidth / 2), y: round(y - 4), "text-anchor": "middle",
        class: "value" }, format(d.value)),
      svg("text", { x: round(x + barWidth / 2), y: height - bottom + 16, "text-anchor": "middle",
        class: "tick-label" }, d.label)));
  });
  chart.append(bars);
  return chart;
}

// Horizontal bars, one row a label (long labels such as user names fit better this way).
export function hBarChart(items, { label = "Bar chart", max, format = defaultFormat,
  width = 460, rowHeight = 22, labelWidth = 140, className = "" } = {}) {
  const top = 4, right = 56;
  const scaleMax = (max ?? Math.max(0, ...items.map((d) => d.value))) || 1;
  const height = top * 2 + Math.max(1, items.length) * rowHeight;
  const chart = frame(width, height, label);
  if (className) chart.classList.add(...className.split(" "));
  const plotW = width - labelWidth - right;
  items.forEach((d, i) => {
    const y = top + i * rowHeight;
    const w = Math.max(0, Math.min(1, d.value / scaleMax)) * plotW;
    chart.append(svg("g", { class: "bar" },
      svg("text", { x: labelWidth - 6, y: y + rowHeight * 0.68, "text-anchor": "end",
        class: "tick-label" }, d.label),
      svg("rect", { x: labelWidth, y: y + 3, width: round(w), height: rowHeight - 6,
        "data-value": d.value }, svg("title", {}, d.title ?? `${d.label}: ${format(d.value)}`)),
      svg("text", { x: round(labelWidth + w + 4), y: y + rowHeight * 0.68, class: "value" },
        format(d.value))));
  });
  return chart;
}

// Bin raw values into `nBins` equal-width integer-friendly bins: [{lo, hi, count}].
export function binValues(values, nBins = 10) {
  if (!values.length) return [];
  const lo = Math.min(...values), hi = Math.max(...values);
  const allInt = values.every(Number.isInteger);
  let width = (hi - lo) / nBins || 1;
  if (allInt) width = Math.max(1, Math.ceil((hi - lo + 1) / nBins));
  const n = allInt ? Math.ceil((hi - lo + 1) / width) : nBins;
  const bins = Array.from({ length: n }, (_, i) => ({ lo: lo + i * width, hi: lo + (i + 1) * width,
    count: 0 }));
  for (const v of values) bins[Math.min(n - 1, Math.floor((v - lo) / width))].count += 1;
  return bins;
}

// Histogram of counts over adjacent bins. bins: [{lo, hi, count}] (hi exclusive) or
// [{label, count}]. Bars touch, as a histogram's should; the x axis names each bin.
export function histogram(bins, { label = "Histogram", height = 180, binWidth = 34,
  xLabel = "", yLabel = "count", className = "" } = {}) {
  const left = 44, right = 10, top = 24, bottom = xLabel ? 44 : 30;
  const width = left + right + Math.max(1, bins.length) * binWidth;
  const plotH = height - top - bottom;
  const maxCount = Math.max(1, ...bins.map((b) => b.count));
  const chart = frame(width, height, label);
  chart.classList.add("histogram");
  if (className) chart.classList.add(...className.split(" "));
  for (const t of ticks(maxCount)) {
    if (!Number.isInteger(t) || t > maxCount) continue;
    const y = round(top + plotH - (t / maxCount) * plotH);
    chart.append(svg("line", { x1: left, x2: width - right, y1: y, y2: y, class: "grid" }),
      svg("text", { x: left - 6, y: y + 4, "text-anchor": "end" }, t));
  }
  const binLabel = (b) => b.label ?? (b.hi - b.lo <= 1 ? `${b.lo}` : `${b.lo}–${b.hi - 1}`);
  bins.forEach((b, i) => {
    const x = left + i * binWidth;
    const h = (b.count / maxCount) * plotH;
    chart.append(svg("g", { class: "bar" },
      svg("rect", { x, y: round(top + plotH - h), width: binWidth - 1, height: round(h),
        "data-count": b.count }, svg("title", {}, `${binLabel(b)}: ${b.count}`)),
      svg("text", { x: x + binWidth / 2, y: height - bottom + 16, "text-anchor": "middle",
        class: "tick-label" }, binLabel(b))));
  });
  if (xLabel) {
    chart.append(svg("text", { x: left + (width - left - right) / 2, y: height - 6,
      "text-anchor": "middle", class: "axis-label" }, xLabel));
  }
  chart.append(svg("text", { x: 4, y: 10, class: "axis-label" }, yLabel));
  return chart;
}

// A line through points [{x, y}] (x ascending), with dots; e.g. a metric over successive runs.
export function lineChart(points, { label = "Line chart", width = 360, height = 160,
  yMax, format = defaultFormat, xFormat = String, className = "" } = {}) {
  const left = 44, right = 12, top = 12, bottom = 28;
  const chart = frame(width, height, label);
  if (className) chart.classList.add(...className.split(" "));
  if (!points.length) return chart;
  const xs = points.map((p) => p.x), ys = points.map((p) => p.y);
  const x0 = Math.min(...xs), x1 = Math.max(...xs);
  const top_ = (yMax ?? Math.max(...ys)) || 1;
  const sx = (x) => left + (x1 === x0 ? 0.5 : (x - x0) / (x1 - x0)) * (width - left - right);
  const sy = (y) => top + (1 - y / top_) * (height - top - bottom);
  for (const t of ticks(top_)) {
    if (t > top_ * 1.0001) continue;
    chart.append(svg("line", { x1: left, x2: width - right, y1: round(sy(t)), y2: round(sy(t)),
      class: "grid" }), svg("text", { x: left - 6, y: round(sy(t)) + 4, "text-anchor": "end" },
      format(t)));
  }
  chart.append(svg("polyline", { class: "line", fill: "none",
    points: points.map((p) => `${round(sx(p.x))},${round(sy(p.y))}`).join(" ") }));
  for (const p of points) {
    chart.append(svg("circle", { cx: round(sx(p.x)), cy: round(sy(p.y)), r: 3.5, class: "dot" },
      svg("title", {}, `${xFormat(p.x)}: ${format(p.y)}`)));
  }
  chart.append(svg("text", { x: left, y: height - 8, class: "tick-label" }, xFormat(x0)),
    svg("text", { x: width - right, y: height - 8, "text-anchor": "end", class: "tick-label" },
      xFormat(x1)));
  return chart;
}

// A reliability diagram: for each probability bin [{low, high, n, mean_probability, accuracy}],
// a bar as tall as the share of right answers, over the bin; the diagonal is perfect calibration
// (a bar above it: the figures were too low; below: too high). Each bar's title gives its counts.
export function reliabilityChart(bins, { label = "Reliability diagram", size = 200,
  className = "" } = {}) {
  const left = 36, right = 8, top = 8, bottom = 30;
  const width = size + left + right, height = size + top + bottom;
  const chart = frame(width, height, label);
  chart.classList.add("reliability");
  if (className) chart.classList.add(...className.split(" "));
  const sx = (p) => round(left + p * size);
  const sy = (p) => round(top + (1 - p) * size);
  for (const t of [0, 0.5, 1]) {
    chart.append(svg("line", { x1: left, x2: left + size, y1: sy(t), y2: sy(t), class: "grid" }),
      svg("text", { x: left - 6, y: sy(t) + 4, "text-anchor": "end" }, `${t * 100}%`),
      svg("text", { x: sx(t), y: height - 14, "text-anchor": "middle" }, `${t * 100}%`));
  }
  const bars = svg("g", { class: "bar" });
  for (const b of bins) {
    const y = sy(b.accuracy);
    bars.append(svg("rect", { x: sx(b.low) + 1, y, width: Math.max(1, sx(b.high) - sx(b.low) - 2),
      height: round(top + size - y) },
    svg("title", {}, `shown ${Math.round(b.low * 100)}-${Math.round(b.high * 100)}%: ${b.n} ` +
      `sentences, mean ${Math.round(b.mean_probability * 100)}%, right ` +
      `${Math.round(b.accuracy * 100)}%`)));
  }
  chart.append(bars,
    svg("line", { x1: sx(0), y1: sy(0), x2: sx(1), y2: sy(1), class: "diagonal" }),
    svg("text", { x: left + size / 2, y: height - 2, "text-anchor": "middle",
      class: "axis-label" }, "probability shown"),
    svg("text", { x: 2, y: top - 1, class: "axis-label" }, "right"));
  return chart;
}
