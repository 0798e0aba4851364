//! Static plots as inline SVG, written directly as text.
//!
//! Why SVG written here rather than a plotting crate or a JavaScript chart library: the page
//! must open offline and survive being mailed, so everything is inline; SVG is vector (sharp at
//! any zoom, prints well), needs no script to render (it shows even where scripts are blocked,
//! e.g. in mail clients and previews), and a decimated polyline per series keeps the page
//! small. The few primitives the flight review needs (time plots with shaded bands, an
//! equal-aspect top view, an oblique 3-D view, histograms) are ~400 lines here, with no
//! dependency to vet or to keep in step with a browser. A vendored JS library would add
//! 100–300 kB of minified code per page and draw nothing without scripts.
//!
//! Decimation: a series longer than the plot's [`BUCKETS`] keeps, per bucket of samples, the
//! first, minimum, maximum and last sample (in time order), so spikes survive and a 60 s log at
//! 200 Hz draws ≈ 4 × 600 points per series instead of 12 000.

use std::fmt::Write as _;

/// Samples buckets a long series is reduced to (per plot width).
pub const BUCKETS: usize = 600;

/// Line colors, in order.
pub const PALETTE: [&str; 8] = [
    "#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf", "#8c564b", "#e377c2",
];

/// One line of a plot.
#[derive(Debug, Clone)]
pub struct Series {
    /// Legend label.
    pub label: String,
    /// Abscissa (time [s] in time plots).
    pub x: Vec<f64>,
    /// Ordinate.
    pub y: Vec<f64>,
    /// Stroke color.
    pub color: &'static str,
    /// Dashed (truth and limits).
    pub dashed: bool,
    /// Draw as a step function (held until the next sample).
    pub step: bool,
}

impl Series {
    /// A solid line.
    pub fn line(label: &str, x: Vec<f64>, y: Vec<f64>, color: &'static str) -> Self {
        Self {
            label: label.into(),
            x,
            y,
            color,
            dashed: false,
            step: false,
        }
    }

    /// This series dashed.
    #[must_use]
    pub fn dashed(mut self) -> Self {
        self.dashed = true;
        self
    }

    /// This series as a step function.
    #[must_use]
    pub fn step(mut self) -> Self {
        self.step = true;
        self
    }
}

/// A shaded time interval (mission phase or control mode).
#[derive(Debug, Clone)]
pub struct Band {
    /// Start [s].
    pub t0: f64,
    /// End [s].
    pub t1: f64,
    /// Label.
    pub label: String,
    /// Fill color.
    pub color: &'static str,
}

/// Shading of every time plot: phase bands over the plot area, mode bands as a strip on top.
#[derive(Debug, Clone, Default)]
pub struct Shading {
    /// Mission phases (full height).
    pub phases: Vec<Band>,
    /// Control modes (top strip).
    pub modes: Vec<Band>,
}

/// A horizontal reference line (limits).
#[derive(Debug, Clone)]
pub struct HLine {
    /// Ordinate.
    pub y: f64,
    /// Label.
    pub label: String,
    /// Color.
    pub color: &'static str,
}

/// Escapes text for HTML/SVG.
pub fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// Compact number for tick labels.
fn num(v: f64) -> String {
    if v == 0.0 {
        return "0".into();
    }
    let a = v.abs();
    if !(1e-3..1e5).contains(&a) {
        return format!("{v:.1e}");
    }
    let s = format!("{v:.4}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    s.to_string()
}

/// "Nice" tick positions covering [lo, hi] (1-2-5 steps).
pub fn ticks(lo: f64, hi: f64, target: usize) -> Vec<f64> {
    if !(lo.is_finite() && hi.is_finite()) || hi <= lo {
        return vec![lo];
    }
    let raw = (hi - lo) / target.max(1) as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * mag);
    let mut v = Vec::new();
    let mut t = (lo / step).ceil() * step;
    while t <= hi + step * 1e-9 && v.len() < 50 {
        v.push(if t.abs() < step * 1e-9 { 0.0 } else { t });
        t += step;
    }
    v
}

/// Indices to draw of a series of `n` samples: all, or per bucket first/min/max/last.
pub fn decimate(y: &[f64], buckets: usize) -> Vec<usize> {
    let n = y.len();
    if n <= buckets * 4 {
        return (0..n).collect();
    }
    let mut out = Vec::with_capacity(buckets * 4);
    for b in 0..buckets {
        let i0 = b * n / buckets;
        let i1 = ((b + 1) * n / buckets).max(i0 + 1);
        let (mut imin, mut imax) = (i0, i0);
        for i in i0..i1 {
            if y[i] < y[imin] || !y[imin].is_finite() {
                imin = i;
            }
            if y[i] > y[imax] || !y[imax].is_finite() {
                imax = i;
            }
        }
        let mut idx = [i0, imin, imax, i1 - 1];
        idx.sort_unstable();
        for i in idx {
            if out.last() != Some(&i) {
                out.push(i);
            }
        }
    }
    out
}

/// Finite range of all series (and extra values), padded by 5 %.
fn range(vals: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in vals.filter(|v| super::series::plottable(*v)) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-12 {
        let d = if lo.abs() > 1e-9 { lo.abs() * 0.1 } else { 1.0 };
        return (lo - d, hi + d);
    }
    let pad = (hi - lo) * 0.05;
    (lo - pad, hi + pad)
}

/// Frame of a plot area: pixel box and data ranges.
struct Frame {
    x0: f64,
    y0: f64,
    w: f64,
    h: f64,
    xr: (f64, f64),
    yr: (f64, f64),
}

impl Frame {
    fn px(&self, x: f64) -> f64 {
        self.x0 + (x - self.xr.0) / (self.xr.1 - self.xr.0) * self.w
    }
    fn py(&self, y: f64) -> f64 {
        self.y0 + self.h - (y - self.yr.0) / (self.yr.1 - self.yr.0) * self.h
    }

    /// Axes, grid and tick labels.
    fn axes(&self, s: &mut String, x_label: &str, y_label: &str) {
        let _ = write!(
            s,
            r##"<rect x="{:.1}" y="{:.1}" width="{:.1}" height="{:.1}" fill="none" stroke="#888"/>"##,
            self.x0, self.y0, self.w, self.h
        );
        for t in ticks(self.xr.0, self.xr.1, 10) {
            let x = self.px(t);
            let _ = write!(
                s,
                r##"<line x1="{x:.1}" y1="{:.1}" x2="{x:.1}" y2="{:.1}" stroke="#e4e4e4"/><text x="{x:.1}" y="{:.1}" class="tk" text-anchor="middle">{}</text>"##,
                self.y0,
                self.y0 + self.h,
                self.y0 + self.h + 13.0,
                num(t)
            );
        }
        for t in ticks(self.yr.0, self.yr.1, 5) {
            let y = self.py(t);
            let _ = write!(
                s,
                r##"<line x1="{:.1}" y1="{y:.1}" x2="{:.1}" y2="{y:.1}" stroke="#e4e4e4"/><text x="{:.1}" y="{:.1}" class="tk" text-anchor="end">{}</text>"##,
                self.x0,
                self.x0 + self.w,
                self.x0 - 4.0,
                y + 3.5,
                num(t)
            );
        }
        let _ = write!(
            s,
            r#"<text x="{:.1}" y="{:.1}" class="ax" text-anchor="middle">{}</text><text x="12" y="{:.1}" class="ax" text-anchor="middle" transform="rotate(-90 12 {:.1})">{}</text>"#,
            self.x0 + self.w / 2.0,
            self.y0 + self.h + 27.0,
            esc(x_label),
            self.y0 + self.h / 2.0,
            self.y0 + self.h / 2.0,
            esc(y_label)
        );
    }

    /// One series as a polyline (broken at non-finite samples).
    fn series(&self, s: &mut String, ser: &Series) {
        let idx = decimate(&ser.y, BUCKETS);
        let mut d = String::with_capacity(idx.len() * 14);
        let mut pen = false;
        for i in idx {
            let (x, y) = (ser.x[i], ser.y[i]);
            if !(x.is_finite() && y.is_finite()) {
                pen = false;
                continue;
            }
            let (px, py) = (self.px(x), self.py(y.clamp(self.yr.0, self.yr.1)));
            // A time beyond the plot's range by hundreds of orders of magnitude: skipped, never
            // drawn as NaN.
            if !(px.is_finite() && py.is_finite()) {
                pen = false;
                continue;
            }
            if !pen {
                let _ = write!(d, "M{px:.1},{py:.1}");
            } else if ser.step {
                let _ = write!(d, "H{px:.1}V{py:.1}");
            } else {
                let _ = write!(d, "L{px:.1},{py:.1}");
            }
            pen = true;
        }
        if d.is_empty() {
            return;
        }
        let _ = write!(
            s,
            r#"<path d="{d}" fill="none" stroke="{}" stroke-width="1.3"{}/>"#,
            ser.color,
            if ser.dashed {
                r#" stroke-dasharray="5 3""#
            } else {
                ""
            }
        );
    }
}

/// Legend entries in one row at (x, y).
fn legend(s: &mut String, x: f64, y: f64, entries: &[(&str, &str, bool)]) {
    let mut cx = x;
    for (label, color, dashed) in entries {
        let _ = write!(
            s,
            r#"<line x1="{cx:.1}" y1="{y:.1}" x2="{:.1}" y2="{y:.1}" stroke="{color}" stroke-width="2"{}/><text x="{:.1}" y="{:.1}" class="lg">{}</text>"#,
            cx + 18.0,
            if *dashed {
                r#" stroke-dasharray="5 3""#
            } else {
                ""
            },
            cx + 22.0,
            y + 4.0,
            esc(label)
        );
        cx += 30.0 + 6.5 * label.chars().count() as f64;
    }
}

fn open_svg(s: &mut String, w: f64, h: f64, id: &str, title: &str) {
    let _ = write!(
        s,
        r#"<figure id="{id}"><figcaption>{}</figcaption><svg class="plot" width="{w:.0}" height="{h:.0}" viewBox="0 0 {w:.0} {h:.0}" role="img">"#,
        esc(title)
    );
}

fn close_svg(s: &mut String) {
    s.push_str("</svg></figure>\n");
}

/// A time plot: `series` over the shading, with reference lines.
pub struct TimePlot<'a> {
    /// Element id.
    pub id: &'a str,
    /// Caption.
    pub title: &'a str,
    /// Y-axis label with unit.
    pub y_label: &'a str,
    /// Lines.
    pub series: Vec<Series>,
    /// Limits.
    pub hlines: Vec<HLine>,
    /// Instants marked by a short red tick on the top edge (deadline misses) [s].
    pub marks: Vec<f64>,
    /// Time range [s].
    pub t_range: (f64, f64),
}

/// Renders a time plot.
pub fn time_plot(p: &TimePlot<'_>, shading: &Shading) -> String {
    let (w, h) = (940.0, 230.0);
    let mut s = String::new();
    open_svg(&mut s, w, h, p.id, p.title);
    let yr = range(
        p.series
            .iter()
            .flat_map(|x| x.y.iter().copied())
            .chain(p.hlines.iter().map(|l| l.y)),
    );
    let f = Frame {
        x0: 62.0,
        y0: 30.0,
        w: w - 80.0,
        h: h - 70.0,
        xr: p.t_range,
        yr,
    };
    for b in &shading.phases {
        let (a, z) = (f.px(b.t0.max(f.xr.0)), f.px(b.t1.min(f.xr.1)));
        if z > a {
            let _ = write!(
                s,
                r#"<rect x="{a:.1}" y="{:.1}" width="{:.1}" height="{:.1}" fill="{}" opacity="0.35"><title>{}</title></rect>"#,
                f.y0,
                z - a,
                f.h,
                b.color,
                esc(&b.label)
            );
            if z - a > 6.5 * b.label.len() as f64 + 4.0 {
                let _ = write!(
                    s,
                    r#"<text x="{:.1}" y="{:.1}" class="bd">{}</text>"#,
                    a + 2.0,
                    f.y0 + f.h - 3.0,
                    esc(&b.label)
                );
            }
        }
    }
    for b in &shading.modes {
        let (a, z) = (f.px(b.t0.max(f.xr.0)), f.px(b.t1.min(f.xr.1)));
        if z > a {
            let _ = write!(
                s,
                r#"<rect x="{a:.1}" y="{:.1}" width="{:.1}" height="6" fill="{}"><title>{}</title></rect>"#,
                f.y0 - 7.0,
                z - a,
                b.color,
                esc(&b.label)
            );
        }
    }
    f.axes(&mut s, "t [s]", p.y_label);
    for l in &p.hlines {
        let y = f.py(l.y);
        let _ = write!(
            s,
            r#"<line x1="{:.1}" y1="{y:.1}" x2="{:.1}" y2="{y:.1}" stroke="{}" stroke-dasharray="2 2"/><text x="{:.1}" y="{:.1}" class="lg" text-anchor="end" fill="{}">{}</text>"#,
            f.x0,
            f.x0 + f.w,
            l.color,
            f.x0 + f.w - 2.0,
            y - 3.0,
            l.color,
            esc(&l.label)
        );
    }
    for ser in &p.series {
        f.series(&mut s, ser);
    }
    if !p.marks.is_empty() {
        // One tick per pixel column at most.
        let mut d = String::new();
        let mut last = f64::NEG_INFINITY;
        for t in &p.marks {
            let x = f.px(*t);
            if x - last >= 1.0 {
                let _ = write!(d, "M{x:.1},{:.1}v10", f.y0);
                last = x;
            }
        }
        let _ = write!(
            s,
            r##"<path d="{d}" stroke="#d62728" stroke-width="1"><title>{} marked</title></path>"##,
            p.marks.len()
        );
    }
    let entries: Vec<_> = p
        .series
        .iter()
        .map(|x| (x.label.as_str(), x.color, x.dashed))
        .collect();
    legend(&mut s, f.x0, 12.0, &entries);
    close_svg(&mut s);
    s
}

/// The top view: north up, east right, equal scale; `pad_half` is half the pad side [m].
pub fn top_view(id: &str, title: &str, series: &[Series], pad_half: f64) -> String {
    let (w, h) = (460.0, 460.0);
    let mut s = String::new();
    open_svg(&mut s, w, h, id, title);
    // x: east (series.y), y: north (series.x).
    let xr = range(
        series
            .iter()
            .flat_map(|a| a.y.iter().copied())
            .chain([-pad_half, pad_half]),
    );
    let yr = range(
        series
            .iter()
            .flat_map(|a| a.x.iter().copied())
            .chain([-pad_half, pad_half]),
    );
    let span = (xr.1 - xr.0).max(yr.1 - yr.0);
    let (cx, cy) = (f64::midpoint(xr.0, xr.1), f64::midpoint(yr.0, yr.1));
    let f = Frame {
        x0: 62.0,
        y0: 30.0,
        w: w - 80.0,
        h: h - 70.0,
        xr: (cx - span / 2.0, cx + span / 2.0),
        yr: (cy - span / 2.0, cy + span / 2.0),
    };
    let (a, b) = (f.px(-pad_half), f.py(pad_half));
    let _ = write!(
        s,
        r##"<rect x="{a:.1}" y="{b:.1}" width="{:.1}" height="{:.1}" fill="#444" opacity="0.25"><title>pad</title></rect>"##,
        f.px(pad_half) - a,
        f.py(-pad_half) - b
    );
    f.axes(&mut s, "east y [m]", "north x [m]");
    for ser in series {
        // Swap: east on the abscissa.
        let swapped = Series {
            x: ser.y.clone(),
            y: ser.x.clone(),
            ..ser.clone()
        };
        f.series_xy(&mut s, &swapped);
    }
    let entries: Vec<_> = series
        .iter()
        .map(|x| (x.label.as_str(), x.color, x.dashed))
        .collect();
    legend(&mut s, f.x0, 12.0, &entries);
    close_svg(&mut s);
    s
}

impl Frame {
    /// An x-y polyline (not a function of x: decimated by index stride).
    fn series_xy(&self, s: &mut String, ser: &Series) {
        let n = ser.x.len();
        let stride = (n / (BUCKETS * 2)).max(1);
        let mut d = String::new();
        let mut pen = false;
        for i in (0..n).step_by(stride).chain(n.checked_sub(1)) {
            let (x, y) = (ser.x[i], ser.y[i]);
            let (px, py) = (self.px(x), self.py(y));
            if !(super::series::plottable(x)
                && super::series::plottable(y)
                && px.is_finite()
                && py.is_finite())
            {
                pen = false;
                continue;
            }
            let _ = write!(d, "{}{px:.1},{py:.1}", if pen { 'L' } else { 'M' });
            pen = true;
        }
        if !d.is_empty() {
            let _ = write!(
                s,
                r#"<path d="{d}" fill="none" stroke="{}" stroke-width="1.3"{}/>"#,
                ser.color,
                if ser.dashed {
                    r#" stroke-dasharray="5 3""#
                } else {
                    ""
                }
            );
        }
    }
}

/// An oblique 3-D view of NED paths (`xyz`: north, east, down per series) over the ground
/// with the pad: azimuth 35° from north, elevation 25°, equal scale on all axes.
pub fn path_3d(
    id: &str,
    title: &str,
    paths: &[(&str, &'static str, bool, [&[f64]; 3])],
    pad_half: f64,
) -> String {
    let (w, h) = (460.0, 460.0);
    let mut s = String::new();
    open_svg(&mut s, w, h, id, title);
    let (az, el) = (35f64.to_radians(), 25f64.to_radians());
    // World (north, east, up) to screen: rotate about the vertical by az, tilt by el.
    let proj = |n: f64, e: f64, u: f64| -> (f64, f64) {
        let sx = e * az.cos() - n * az.sin();
        let depth = e * az.sin() + n * az.cos();
        let sy = u * el.cos() - depth * el.sin();
        (sx, sy)
    };
    let mut pts: Vec<(f64, f64)> = Vec::new();
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for (_, _, _, xyz) in paths {
        for ((n, e), z) in xyz[0].iter().zip(xyz[1]).zip(xyz[2]) {
            let v = [*n, *e, -z];
            if v.iter().all(|c| super::series::plottable(*c)) {
                for k in 0..3 {
                    lo[k] = lo[k].min(v[k]);
                    hi[k] = hi[k].max(v[k]);
                }
            }
        }
    }
    for k in 0..2 {
        lo[k] = lo[k].min(-pad_half);
        hi[k] = hi[k].max(pad_half);
    }
    lo[2] = lo[2].min(0.0);
    if !lo.iter().chain(&hi).all(|v| v.is_finite()) {
        lo = [-1.0; 3];
        hi = [1.0; 3];
    }
    let ground = [
        (lo[0], lo[1]),
        (lo[0], hi[1]),
        (hi[0], hi[1]),
        (hi[0], lo[1]),
    ];
    for (n, e) in ground {
        pts.push(proj(n, e, 0.0));
        pts.push(proj(n, e, hi[2].max(0.1)));
    }
    let (mut sx0, mut sx1, mut sy0, mut sy1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for (x, y) in &pts {
        sx0 = sx0.min(*x);
        sx1 = sx1.max(*x);
        sy0 = sy0.min(*y);
        sy1 = sy1.max(*y);
    }
    let scale = ((w - 40.0) / (sx1 - sx0).max(1e-6)).min((h - 60.0) / (sy1 - sy0).max(1e-6));
    let to_px = |(x, y): (f64, f64)| -> (f64, f64) {
        (
            20.0 + (x - sx0) * scale + ((w - 40.0) - (sx1 - sx0) * scale) / 2.0,
            h - 20.0 - (y - sy0) * scale - ((h - 60.0) - (sy1 - sy0) * scale) / 2.0,
        )
    };
    let poly = |c: &[(f64, f64)]| -> String {
        c.iter()
            .map(|&(n, e)| {
                let (x, y) = to_px(proj(n, e, 0.0));
                format!("{x:.1},{y:.1}")
            })
            .collect::<Vec<_>>()
            .join(" ")
    };
    let _ = write!(
        s,
        r##"<polygon points="{}" fill="#f3f3f3" stroke="#999"/>"##,
        poly(&ground)
    );
    // Ground grid lines along north and east.
    for t in ticks(lo[0], hi[0], 6) {
        let (a, b) = (to_px(proj(t, lo[1], 0.0)), to_px(proj(t, hi[1], 0.0)));
        let _ = write!(
            s,
            r##"<line x1="{:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="#ddd"/>"##,
            a.0, a.1, b.0, b.1
        );
    }
    for t in ticks(lo[1], hi[1], 6) {
        let (a, b) = (to_px(proj(lo[0], t, 0.0)), to_px(proj(hi[0], t, 0.0)));
        let _ = write!(
            s,
            r##"<line x1="{:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="#ddd"/>"##,
            a.0, a.1, b.0, b.1
        );
    }
    let pad = [
        (-pad_half, -pad_half),
        (-pad_half, pad_half),
        (pad_half, pad_half),
        (pad_half, -pad_half),
    ];
    let _ = write!(
        s,
        r##"<polygon points="{}" fill="#444" opacity="0.45"><title>pad</title></polygon>"##,
        poly(&pad)
    );
    // North arrow and height scale.
    let (o, nn) = (
        to_px(proj(lo[0], lo[1], 0.0)),
        to_px(proj(lo[0] + (hi[0] - lo[0]) * 0.25, lo[1], 0.0)),
    );
    let _ = write!(
        s,
        r##"<line x1="{:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="#333" stroke-width="1.5"/><text x="{:.1}" y="{:.1}" class="tk">N</text>"##,
        o.0,
        o.1,
        nn.0,
        nn.1,
        nn.0 + 3.0,
        nn.1
    );
    let top = to_px(proj(lo[0], lo[1], hi[2]));
    let _ = write!(
        s,
        r##"<line x1="{:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="#333" stroke-dasharray="2 2"/><text x="{:.1}" y="{:.1}" class="tk">h {} m</text>"##,
        o.0,
        o.1,
        top.0,
        top.1,
        top.0 + 3.0,
        top.1,
        num(hi[2])
    );
    for (_, color, dashed, xyz) in paths {
        let n = xyz[0].len();
        let stride = (n / (BUCKETS * 2)).max(1);
        let mut d = String::new();
        let mut shadow = String::new();
        let mut pen = false;
        for i in (0..n).step_by(stride).chain(n.checked_sub(1)) {
            let (a, b, c) = (xyz[0][i], xyz[1][i], -xyz[2][i]);
            let (x, y) = to_px(proj(a, b, c));
            let (gx, gy) = to_px(proj(a, b, 0.0));
            let plottable = super::series::plottable;
            if !([a, b, c].into_iter().all(plottable)
                && [x, y, gx, gy].iter().all(|v| v.is_finite()))
            {
                pen = false;
                continue;
            }
            let m = if pen { 'L' } else { 'M' };
            let _ = write!(d, "{m}{x:.1},{y:.1}");
            let _ = write!(shadow, "{m}{gx:.1},{gy:.1}");
            pen = true;
        }
        let dash = if *dashed {
            r#" stroke-dasharray="5 3""#
        } else {
            ""
        };
        let _ = write!(
            s,
            r#"<path d="{shadow}" fill="none" stroke="{color}" opacity="0.25"{dash}/><path d="{d}" fill="none" stroke="{color}" stroke-width="1.5"{dash}/>"#
        );
    }
    let entries: Vec<_> = paths.iter().map(|(l, c, d, _)| (*l, *c, *d)).collect();
    legend(&mut s, 20.0, 12.0, &entries);
    close_svg(&mut s);
    s
}

/// A histogram of `values` — (value, count) pairs, as [`super::series::Hist::weighted`] gives
/// them — with `bins` bins; `mark` draws a vertical reference (e.g. the period) with its label.
pub fn histogram(
    id: &str,
    title: &str,
    x_label: &str,
    values: &[(f64, u64)],
    bins: usize,
    mark: Option<(f64, &str)>,
) -> String {
    let (w, h) = (460.0, 230.0);
    let mut s = String::new();
    open_svg(&mut s, w, h, id, title);
    let finite: Vec<(f64, u64)> = values
        .iter()
        .copied()
        .filter(|v| super::series::plottable(v.0))
        .collect();
    let (mut lo, mut hi) = range(finite.iter().map(|v| v.0).chain(mark.map(|m| m.0)));
    if finite.iter().all(|v| v.0 >= 0.0) {
        lo = lo.max(0.0);
    }
    if hi <= lo {
        hi = lo + 1.0;
    }
    let bins = bins.max(1);
    let mut counts = vec![0u64; bins];
    for (v, c) in &finite {
        let b = (((v - lo) / (hi - lo)) * bins as f64) as usize;
        counts[b.min(bins - 1)] += c;
    }
    // Log scale of counts: rare slow ticks stay visible next to thousands of nominal ones.
    let cmax = counts.iter().copied().max().unwrap_or(1).max(1);
    let f = Frame {
        x0: 62.0,
        y0: 20.0,
        w: w - 80.0,
        h: h - 60.0,
        xr: (lo, hi),
        yr: (0.0, ((cmax as f64) + 1.0).log10() * 1.05),
    };
    f.axes(&mut s, x_label, "log10(count + 1)");
    let bw = f.w / bins as f64;
    for (i, c) in counts.iter().enumerate() {
        if *c == 0 {
            continue;
        }
        let top = f.py((*c as f64 + 1.0).log10());
        let _ = write!(
            s,
            r##"<rect x="{:.1}" y="{top:.1}" width="{:.1}" height="{:.1}" fill="#1f77b4"><title>{c}</title></rect>"##,
            f.x0 + i as f64 * bw,
            (bw - 0.5).max(0.5),
            f.y0 + f.h - top
        );
    }
    if let Some((m, label)) = mark {
        let x = f.px(m);
        let _ = write!(
            s,
            r##"<line x1="{x:.1}" y1="{:.1}" x2="{x:.1}" y2="{:.1}" stroke="#d62728" stroke-dasharray="3 2"/><text x="{:.1}" y="{:.1}" class="lg" fill="#d62728">{}</text>"##,
            f.y0,
            f.y0 + f.h,
            x + 3.0,
            f.y0 + 10.0,
            esc(label)
        );
    }
    close_svg(&mut s);
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decimation_keeps_extremes_and_bounds_the_point_count() {
        let mut y: Vec<f64> = (0..12_000).map(|i| (f64::from(i) * 0.01).sin()).collect();
        y[7777] = 50.0;
        y[3333] = -50.0;
        let idx = decimate(&y, BUCKETS);
        assert!(idx.len() <= BUCKETS * 4);
        assert!(idx.contains(&7777) && idx.contains(&3333));
        assert!(idx.windows(2).all(|w| w[0] < w[1]));
        assert_eq!((idx[0], *idx.last().unwrap()), (0, 11_999));
        // Short series are drawn whole.
        assert_eq!(decimate(&y[..100], BUCKETS).len(), 100);
    }

    #[test]
    fn ticks_are_round_and_cover_the_range() {
        assert_eq!(ticks(0.0, 10.0, 5), [0.0, 2.0, 4.0, 6.0, 8.0, 10.0]);
        let t = ticks(-0.37, 1.21, 5);
        assert!(t[0] >= -0.37 && *t.last().unwrap() <= 1.21 + 1e-9);
        assert!(t.windows(2).all(|w| ((w[1] - w[0]) - 0.5).abs() < 1e-12));
    }

    #[test]
    fn text_is_escaped() {
        assert_eq!(esc("a<b & \"c\">"), "a&lt;b &amp; &quot;c&quot;&gt;");
    }

    #[test]
    fn values_of_1e308_are_clipped_never_drawn_as_nan() {
        // GIVEN series of ±1e308 and a time of 1e308 beside ordinary values
        let t: Vec<f64> = (0..100).map(f64::from).collect();
        let mut y: Vec<f64> = t.iter().map(|v| v * 0.01).collect();
        y[10] = 1e308;
        y[20] = -1e308;
        let mut tt = t.clone();
        tt[50] = 1e308;
        let huge = Series::line("huge", t.clone(), vec![1e308; 100], PALETTE[1]);
        let p = TimePlot {
            id: "f",
            title: "t",
            y_label: "y",
            series: vec![
                Series::line("y", t.clone(), y.clone(), PALETTE[0]),
                Series::line("late", tt.clone(), y.clone(), PALETTE[2]),
                huge,
            ],
            hlines: vec![],
            marks: vec![],
            t_range: (0.0, 99.0),
        };
        let svg = time_plot(&p, &Shading::default());
        let top = top_view(
            "g",
            "t",
            &[Series::line("p", y.clone(), tt.clone(), PALETTE[0])],
            0.5,
        );
        let path = path_3d(
            "h",
            "t",
            &[("p", PALETTE[0], false, [&y[..], &tt[..], &y[..]])],
            0.5,
        );
        let hist = histogram("k", "t", "x", &[(1e308, 3), (1.0, 5)], 10, None);
        // THEN no path holds NaN or inf, and the ordinary values are drawn on a sane scale.
        for s in [&svg, &top, &path, &hist] {
            assert!(!s.contains("NaN") && !s.contains("inf"), "{s}");
        }
        assert!(svg.matches("<path").count() >= 3, "{svg}");
    }
}
