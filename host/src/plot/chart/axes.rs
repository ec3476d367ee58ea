//! The axes of a panel: its ranges, our own ticks and tick labels, and the
//! guide lines clipped to it.

use super::*;

/// A linear axis in display coordinates with our own ticks: `major` are
/// labelled (and get bold grid lines), `minor` get light grid lines.
#[derive(Clone, Debug)]
pub(super) struct TickedAxis {
    lo: f64,
    hi: f64,
    major: Vec<f64>,
    minor: Vec<f64>,
}

impl TickedAxis {
    pub(super) fn new((lo, hi): (f64, f64), major: Vec<f64>, minor: Vec<f64>) -> TickedAxis {
        TickedAxis {
            lo,
            hi,
            major,
            minor,
        }
    }
}

impl Ranged for TickedAxis {
    type FormatOption = DefaultFormatting;
    type ValueType = f64;

    fn map(&self, v: &f64, limit: (i32, i32)) -> i32 {
        let t = if self.hi > self.lo {
            (v - self.lo) / (self.hi - self.lo)
        } else {
            0.5
        };
        limit.0 + (t * f64::from(limit.1 - limit.0)).round() as i32
    }

    fn key_points<Hint: KeyPointHint>(&self, hint: Hint) -> Vec<f64> {
        if hint.weight().allow_light_points() {
            self.minor.clone()
        } else {
            self.major.clone()
        }
    }

    fn range(&self) -> std::ops::Range<f64> {
        self.lo..self.hi
    }
}

/// Display-coordinate ranges of a panel (log10 on log axes).
pub(super) fn panel_ranges<P: Plotted>(panel: &Panel<P>) -> Option<((f64, f64), (f64, f64))> {
    let rows: Vec<&P> = panel.series.iter().flat_map(|s| s.points.iter()).collect();
    let pick = |axis: &Axis, vals: Vec<f64>| -> Option<(f64, f64)> {
        if let Some((a, b)) = axis.range {
            return Some((axis.to_display(a), axis.to_display(b)));
        }
        let vals: Vec<f64> = vals
            .into_iter()
            .filter(|v| v.is_finite() && (!axis.log || *v > 0.0))
            .map(|v| axis.to_display(v))
            .collect();
        let lo = vals.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = vals.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        if !lo.is_finite() {
            return None;
        }
        let span = hi - lo;
        let pad = if axis.log {
            (0.06 * span).max(0.12)
        } else if span > 0.0 {
            0.06 * span
        } else {
            0.05 * lo.abs().max(1e-3)
        };
        Some((lo - pad, hi + pad))
    };
    let xs = rows.iter().map(|r| r.x()).collect();
    let mut ys: Vec<f64> = Vec::new();
    let mut bars: Vec<f64> = Vec::new();
    for r in &rows {
        let y = r.y();
        ys.push(y);
        if let Some(e) = r.y_err().filter(|e| e.is_finite()) {
            // Error bars widen the range, but at most threefold on log axes
            // and by the values' own spread on linear ones (a huge error
            // must not flatten the values into one line).
            let (lo, hi) = (y - e, y + e);
            if panel.y.log {
                ys.push(hi.min(3.0 * y));
                if lo > 0.0 {
                    ys.push(lo.max(y / 3.0));
                }
            } else {
                bars.extend([lo, hi]);
            }
        }
    }
    if let Some(h) = panel.hline {
        ys.push(h);
    }
    let finite = || ys.iter().copied().filter(|v| v.is_finite());
    let (vlo, vhi) = (
        finite().fold(f64::INFINITY, f64::min),
        finite().fold(f64::NEG_INFINITY, f64::max),
    );
    if vlo.is_finite() {
        let reach = (vhi - vlo).max(0.1 * vlo.abs().max(vhi.abs())).max(1e-300);
        ys.extend(bars.iter().map(|b| b.clamp(vlo - reach, vhi + reach)));
    }
    Some((pick(&panel.x, xs)?, pick(&panel.y, ys)?))
}

/// Major (labelled) and minor ticks in display coordinates.
pub(super) fn ticks(axis: &Axis, (lo, hi): (f64, f64)) -> (Vec<f64>, Vec<f64>) {
    // A range no data of ours gives (infinite, or thousands of decades or
    // steps): no ticks rather than a list of billions.
    let steps = if axis.log {
        hi - lo
    } else {
        (hi - lo) / nice_step((hi - lo) / 6.0) * 5.0
    };
    if !(lo.is_finite() && hi.is_finite() && steps.is_finite() && steps <= 10_000.0) {
        return (Vec::new(), Vec::new());
    }
    if axis.log {
        let decades: Vec<i32> = ((lo.ceil() as i32)..=(hi.floor() as i32)).collect();
        let span = hi - lo;
        let in_range = |v: f64| v >= lo - 1e-9 && v <= hi + 1e-9;
        let multiples = |ms: &[f64]| -> Vec<f64> {
            let mut v = Vec::new();
            for d in (lo.floor() as i32)..=(hi.ceil() as i32) {
                for m in ms {
                    let t = d as f64 + m.log10();
                    if in_range(t) {
                        v.push(t);
                    }
                }
            }
            v
        };
        let all: Vec<f64> = multiples(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0]);
        let major: Vec<f64> = if decades.len() >= 3 {
            let step = decades.len().div_ceil(7).max(1);
            decades
                .iter()
                .filter(|d| d.rem_euclid(step as i32) == 0)
                .map(|d| *d as f64)
                .collect()
        } else {
            let m125 = multiples(&[1.0, 2.0, 5.0]);
            if m125.len() >= 3 {
                m125
            } else {
                all.clone()
            }
        };
        let minor = if span <= 6.0 { all } else { Vec::new() };
        (major, minor)
    } else {
        let step = nice_step((hi - lo) / 6.0);
        let first = (lo / step).ceil() as i64;
        let last = (hi / step).floor() as i64;
        let major: Vec<f64> = (first..=last).map(|i| i as f64 * step).collect();
        let minor_step = step / 5.0;
        let minor = ((lo / minor_step).ceil() as i64..=(hi / minor_step).floor() as i64)
            .map(|i| i as f64 * minor_step)
            .collect();
        (major, minor)
    }
}

pub(super) fn nice_step(raw: f64) -> f64 {
    if !(raw.is_finite() && raw > 0.0) {
        return 1.0;
    }
    let p = 10f64.powf(raw.log10().floor());
    let m = raw / p;
    let nice = if m < 1.5 {
        1.0
    } else if m < 3.5 {
        2.0
    } else if m < 7.5 {
        5.0
    } else {
        10.0
    };
    nice * p
}

/// The tick label at display coordinate `d`.
pub(super) fn tick_label(axis: &Axis, d: f64, step: f64) -> String {
    if axis.log {
        if step < 0.99 && (-2.0..3.0).contains(&d) {
            // 1-2-5 ticks near 1: plain numbers read better.
            return sig(10f64.powf(d), 3);
        }
        let e = (d + 1e-9).floor();
        let m = 10f64.powf(d - e).round();
        let e = e as i32;
        if m == 1.0 {
            format!("10{}", superscript(e))
        } else {
            format!("{m}×10{}", superscript(e))
        }
    } else {
        let dec = (-(step.log10().floor()) as i32).max(0) as usize;
        let s = format!("{:.*}", dec, d);
        let s = if s.trim_start_matches(['-', '0', '.']).is_empty() {
            format!("{:.*}", dec, 0.0)
        } else {
            s
        };
        s.replace('-', "−")
    }
}

/// Where the guide line crosses the panel, in display coordinates.
pub(super) fn guide_segment<P>(
    panel: &Panel<P>,
    g: &Guide,
    (x0, x1): (f64, f64),
    (y0, y1): (f64, f64),
) -> Option<((f64, f64), (f64, f64))> {
    if !(panel.x.log && panel.y.log && g.amp > 0.0) {
        return None;
    }
    let f = |x: f64| g.amp.log10() + g.slope * x;
    clip_segment((x0, f(x0)), (x1, f(x1)), (x0, x1), (y0, y1))
}

/// Liang-Barsky clipping of a segment to a rectangle.
pub(super) fn clip_segment(
    a: (f64, f64),
    b: (f64, f64),
    (xmin, xmax): (f64, f64),
    (ymin, ymax): (f64, f64),
) -> Option<((f64, f64), (f64, f64))> {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for (p, q) in [
        (-dx, a.0 - xmin),
        (dx, xmax - a.0),
        (-dy, a.1 - ymin),
        (dy, ymax - a.1),
    ] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else {
            let t = q / p;
            if p < 0.0 {
                t0 = t0.max(t);
            } else {
                t1 = t1.min(t);
            }
        }
    }
    let ends = (
        (a.0 + t0 * dx, a.1 + t0 * dy),
        (a.0 + t1 * dx, a.1 + t1 * dy),
    );
    (t0 < t1).then_some(ends)
}
