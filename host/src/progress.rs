//! Progress reporting for one long run: an indicatif bar on a terminal, and
//! one plain line every few seconds in batch logs, where indicatif would
//! print nothing at all.
//!
//! This module owns [`Progress`], the pure line formatter
//! [`format_plain_line`] and the ETA estimate [`recent_rate`].
//!
//! Why it exists: indicatif hides itself when stderr is not a terminal or
//! `TERM` is unset or `dumb`, so a Slurm log would otherwise show no sign of
//! life for days. And the step loop calls [`Progress::update`] every step, so
//! that call must cost a few nanoseconds when there is nothing to show.
//!
//! - **Terminal** (indicatif's own judgement: `ProgressDrawTarget::stderr()`
//!   is not hidden): a bar in micro-units of the limiting quantity
//!   (position = γ·10⁶, length = target·10⁶), drawn with
//!   `{prefix} [{elapsed_precise}] {wide_bar} γ={value}/{target} ({percent}%) ETA {eta} | {msg}`.
//! - **Not a terminal**: a line such as
//!   `[progress] rho=0.8400 sigma=1e-4 strain=1.86/200 (0.9%) elapsed=1m12s eta=2h13m <msg>`
//!   to stderr every [`DEFAULT_INTERVAL`] (or to any writer, see
//!   [`Progress::to_writer`]).
//!
//! **Which quantity.** A run may be limited by total strain, by simulated
//! time, or by both (whichever comes first). Progress is shown in the
//! quantity that is further along (the larger fraction of its target), so a
//! run limited by time rather than strain shows `t=…/…`.
//!
//! **ETA** is computed from the rate over the recent window, not from the
//! start: the window is the last [`ETA_WINDOW_FRACTION`] (10%) of the target,
//! but at least the last [`ETA_WINDOW_MIN`] (one minute) of wall time. Under
//! stress control the strain rate changes during the transient, so the ETA
//! is only honest once the run is past it; a resumed run's ETA is not
//! skewed by the strain done before the restart. "elapsed" is the wall time
//! of this process.
//!
//! **Cost.** `update` decrements a counter and returns; only every `stride`
//! calls does it read the clock. The stride adapts so that the clock is read
//! about every [`CHECK_PERIOD`] (0.1 s) whatever a step costs (capped at
//! 2²⁰ calls, and it at most doubles per check so that a sudden slowdown is
//! caught quickly). The message closure is called only when something is
//! shown. Output errors are ignored: progress must never stop a run.

use std::collections::VecDeque;
use std::fmt::Write as _;
use std::io::{self, Write};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressState, ProgressStyle};

/// Interval between plain progress lines when stderr is not a terminal.
pub const DEFAULT_INTERVAL: Duration = Duration::from_secs(10);
/// How often `update` aims to read the clock.
pub const CHECK_PERIOD: Duration = Duration::from_millis(100);
/// Shortest wall-time window of the ETA rate.
pub const ETA_WINDOW_MIN: Duration = Duration::from_secs(60);
/// Shortest progress window of the ETA rate, as a fraction of the target.
pub const ETA_WINDOW_FRACTION: f64 = 0.1;

/// Largest number of `update` calls between two clock reads.
const MAX_STRIDE: u32 = 1 << 20;
/// Samples kept for the ETA window; when full, every other one is dropped
/// and the sampling period doubles, so the history spans the whole run.
const HISTORY_CAP: usize = 2048;
/// Initial sampling period of the history.
const SAMPLE_PERIOD: Duration = Duration::from_millis(500);
/// Bar positions are the quantity times this.
const BAR_SCALE: f64 = 1e6;
/// The ETA shared with the bar's `{eta}` key when it is unknown.
const ETA_UNKNOWN: u64 = u64::MAX;

/// One point of (wall seconds since start, strain, time).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Wall-clock seconds since the [`Progress`] was created.
    pub wall: f64,
    /// Total strain γ.
    pub strain: f64,
    /// Simulated time.
    pub time: f64,
}

/// The quantity progress is measured in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Unit {
    Strain,
    Time,
}

impl Unit {
    fn of(self, s: &Sample) -> f64 {
        match self {
            Unit::Strain => s.strain,
            Unit::Time => s.time,
        }
    }
    /// Name in plain lines.
    fn word(self) -> &'static str {
        match self {
            Unit::Strain => "strain",
            Unit::Time => "t",
        }
    }
    /// Symbol on the bar.
    fn symbol(self) -> &'static str {
        match self {
            Unit::Strain => "γ",
            Unit::Time => "t",
        }
    }
}

enum Sink {
    /// indicatif bar; `eta` holds the ETA in whole seconds for the `{eta}` key.
    Bar {
        pb: ProgressBar,
        eta: Arc<AtomicU64>,
        unit: Option<Unit>,
    },
    /// Plain lines to a writer.
    Plain(Mutex<Box<dyn Write + Send>>),
}

/// Progress of one run; see the module docs.
pub struct Progress {
    label: String,
    target_strain: Option<f64>,
    target_time: Option<f64>,
    sink: Sink,
    /// Time between plain lines. Zero: a line on every `update` (tests).
    pub interval: Duration,
    start: Instant,
    countdown: u32,
    stride: u32,
    last_check: Instant,
    last_print: Option<Instant>,
    last_sample: Option<Instant>,
    sample_period: Duration,
    history: VecDeque<Sample>,
    latest: Option<Sample>,
    finished: bool,
}

impl std::fmt::Debug for Progress {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Progress")
            .field("label", &self.label)
            .field("target_strain", &self.target_strain)
            .field("target_time", &self.target_time)
            .field("tty", &self.is_tty())
            .field("interval", &self.interval)
            .field("stride", &self.stride)
            .field("latest", &self.latest)
            .finish_non_exhaustive()
    }
}

impl Progress {
    /// Progress on stderr: a bar on a terminal, otherwise a plain line every
    /// [`DEFAULT_INTERVAL`]. `label` identifies the run, e.g.
    /// `"rho=0.8400 sigma=1e-4"`. Either target may be `None`; with both,
    /// the run ends at whichever comes first.
    pub fn new(label: &str, target_strain: Option<f64>, target_time: Option<f64>) -> Self {
        Self::with_interval(label, target_strain, target_time, DEFAULT_INTERVAL)
    }

    /// Like [`Progress::new`], with another interval between plain lines.
    pub fn with_interval(
        label: &str,
        target_strain: Option<f64>,
        target_time: Option<f64>,
        interval: Duration,
    ) -> Self {
        let target = ProgressDrawTarget::stderr();
        if target.is_hidden() {
            return Self::to_writer(
                label,
                target_strain,
                target_time,
                Box::new(io::stderr()),
                interval,
            );
        }
        // Style, length and prefix are set before the first draw, so the
        // default style never flashes up.
        let (unit, len) = match (target_strain, target_time) {
            (Some(t), _) => (Unit::Strain, Some(t)),
            (None, Some(t)) => (Unit::Time, Some(t)),
            (None, None) => (Unit::Strain, None),
        };
        let eta = Arc::new(AtomicU64::new(ETA_UNKNOWN));
        let pb = ProgressBar::with_draw_target(len.map(to_bar), ProgressDrawTarget::hidden())
            .with_style(bar_style(unit, Arc::clone(&eta), len.is_some()))
            .with_prefix(label.to_owned());
        pb.set_draw_target(target);
        let sink = Sink::Bar {
            pb,
            eta,
            unit: Some(unit),
        };
        Self::build(label, target_strain, target_time, sink, interval)
    }

    /// Plain lines to `out` every `interval` (zero: on every `update`),
    /// whatever stderr is. For tests and for logs kept in a file.
    pub fn to_writer(
        label: &str,
        target_strain: Option<f64>,
        target_time: Option<f64>,
        out: Box<dyn Write + Send>,
        interval: Duration,
    ) -> Self {
        let sink = Sink::Plain(Mutex::new(out));
        Self::build(label, target_strain, target_time, sink, interval)
    }

    fn build(
        label: &str,
        target_strain: Option<f64>,
        target_time: Option<f64>,
        sink: Sink,
        interval: Duration,
    ) -> Self {
        let now = Instant::now();
        Progress {
            label: label.to_owned(),
            target_strain,
            target_time,
            sink,
            interval,
            start: now,
            countdown: 1,
            stride: 1,
            last_check: now,
            last_print: None,
            last_sample: None,
            sample_period: SAMPLE_PERIOD,
            history: VecDeque::with_capacity(HISTORY_CAP),
            latest: None,
            finished: false,
        }
    }

    /// Is this drawing an indicatif bar (rather than plain lines)?
    pub fn is_tty(&self) -> bool {
        matches!(self.sink, Sink::Bar { .. })
    }

    /// Report the current total strain and simulated time. Call it every
    /// step: it costs a counter decrement unless the clock is due (module
    /// docs). `msg` is called only when a line or the bar is refreshed.
    #[inline]
    pub fn update(&mut self, strain: f64, time: f64, msg: &dyn Fn() -> String) {
        self.countdown -= 1;
        if self.countdown != 0 {
            return;
        }
        self.check(strain, time, msg);
    }

    #[cold]
    #[inline(never)]
    fn check(&mut self, strain: f64, time: f64, msg: &dyn Fn() -> String) {
        if self.finished {
            self.countdown = u32::MAX;
            return;
        }
        let now = Instant::now();
        self.adapt_stride(now);
        let sample = Sample {
            wall: now.duration_since(self.start).as_secs_f64(),
            strain,
            time,
        };
        self.latest = Some(sample);
        self.record(now, sample);
        match &self.sink {
            Sink::Bar { .. } => self.draw_bar(sample, msg),
            Sink::Plain(_) => {
                let due = match self.last_print {
                    None => true,
                    Some(t) => now.duration_since(t) >= self.interval,
                };
                if due {
                    self.last_print = Some(now);
                    let line = self.status_line(sample, &msg());
                    self.write_plain(&line);
                }
            }
        }
    }

    /// Choose the next stride so that the clock is read about every
    /// [`CHECK_PERIOD`].
    fn adapt_stride(&mut self, now: Instant) {
        if self.interval.is_zero() && !self.is_tty() {
            self.stride = 1;
        } else {
            let dt = now.duration_since(self.last_check).as_secs_f64();
            let per_call = dt / f64::from(self.stride);
            let want = if per_call > 0.0 {
                CHECK_PERIOD.as_secs_f64() / per_call
            } else {
                f64::from(MAX_STRIDE)
            };
            let cap = self.stride.saturating_mul(2).min(MAX_STRIDE);
            // `want` is positive; the cast saturates and the clamp bounds it.
            self.stride = (want as u32).clamp(1, cap);
        }
        self.countdown = self.stride;
        self.last_check = now;
    }

    /// Append to the ETA history at most every `sample_period`.
    fn record(&mut self, now: Instant, sample: Sample) {
        let due = match self.last_sample {
            None => true,
            Some(t) => now.duration_since(t) >= self.sample_period,
        };
        if !due {
            return;
        }
        if self.history.len() >= HISTORY_CAP {
            let mut i = 0;
            self.history.retain(|_| {
                i += 1;
                i % 2 == 1
            });
            self.sample_period *= 2;
        }
        self.history.push_back(sample);
        self.last_sample = Some(now);
    }

    /// The limiting quantity now, with its target: the one with the larger
    /// fraction done. `None` without any target.
    fn unit(&self, s: &Sample) -> Option<(Unit, f64)> {
        let frac = |v: f64, t: Option<f64>| t.map(|t| (v / t, t));
        match (
            frac(s.strain, self.target_strain),
            frac(s.time, self.target_time),
        ) {
            (Some((fs, ts)), Some((ft, tt))) => Some(if ft > fs {
                (Unit::Time, tt)
            } else {
                (Unit::Strain, ts)
            }),
            (Some((_, ts)), None) => Some((Unit::Strain, ts)),
            (None, Some((_, tt))) => Some((Unit::Time, tt)),
            (None, None) => None,
        }
    }

    /// Rate of the limiting quantity over the recent window, per second.
    fn rate(&self, unit: Unit, target: f64, now: &Sample) -> Option<f64> {
        let (a, b) = self.history.as_slices();
        let mut all: Vec<Sample> = Vec::with_capacity(a.len() + b.len());
        all.extend_from_slice(a);
        all.extend_from_slice(b);
        let values: Vec<(f64, f64)> = all.iter().map(|s| (s.wall, unit.of(s))).collect();
        recent_rate(
            &values,
            (now.wall, unit.of(now)),
            ETA_WINDOW_FRACTION * target,
            ETA_WINDOW_MIN.as_secs_f64(),
        )
    }

    fn status_line(&self, s: Sample, msg: &str) -> String {
        let elapsed = secs(s.wall);
        match self.unit(&s) {
            Some((unit, target)) => format_plain_line(
                &self.label,
                unit.word(),
                unit.of(&s),
                Some(target),
                elapsed,
                self.rate(unit, target, &s),
                msg,
            ),
            None => format_plain_line(&self.label, "strain", s.strain, None, elapsed, None, msg),
        }
    }

    fn draw_bar(&mut self, s: Sample, msg: &dyn Fn() -> String) {
        let (unit, target) = match self.unit(&s) {
            Some((u, t)) => (u, Some(t)),
            None => (Unit::Strain, None),
        };
        let rate = target.and_then(|t| self.rate(unit, t, &s));
        let eta_secs = match (target, rate) {
            (Some(t), Some(r)) => eta_seconds(unit.of(&s), t, r),
            _ => None,
        };
        let Sink::Bar {
            pb,
            eta,
            unit: shown,
        } = &mut self.sink
        else {
            return;
        };
        if *shown != Some(unit) {
            pb.set_style(bar_style(unit, Arc::clone(eta), target.is_some()));
            match target {
                Some(t) => pb.set_length(to_bar(t)),
                None => pb.unset_length(),
            }
            *shown = Some(unit);
        }
        eta.store(
            eta_secs.map_or(ETA_UNKNOWN, |e| e.min(ETA_UNKNOWN as f64 - 1.0) as u64),
            Ordering::Relaxed,
        );
        pb.set_message(msg());
        pb.set_position(to_bar(unit.of(&s)));
    }

    fn write_plain(&self, line: &str) {
        if let Sink::Plain(out) = &self.sink {
            let mut buf = String::with_capacity(line.len() + 1);
            buf.push_str(line);
            buf.push('\n');
            // A poisoned lock only means another thread panicked mid-write.
            let mut w = match out.lock() {
                Ok(w) => w,
                Err(p) => p.into_inner(),
            };
            let _ = w.write_all(buf.as_bytes());
            let _ = w.flush();
        }
    }

    /// Print a message line without garbling the bar (above it on a
    /// terminal; as its own line in a log).
    pub fn println(&self, line: &str) {
        match &self.sink {
            Sink::Bar { pb, .. } => pb.println(line),
            Sink::Plain(_) => self.write_plain(line),
        }
    }

    /// End the display and print `line` (e.g. "done: γ=200 in 5h" or
    /// "jammed at γ=…"). The bar is left as it stands (not forced to 100%);
    /// in a log, a last status line precedes `line`. Later `update`s do
    /// nothing.
    pub fn finish(&mut self, line: &str) {
        if self.finished {
            return;
        }
        self.finished = true;
        self.countdown = u32::MAX;
        match &self.sink {
            Sink::Bar { pb, .. } => {
                pb.abandon();
                eprintln!("{line}");
            }
            Sink::Plain(_) => {
                if let Some(s) = self.latest {
                    let status = self.status_line(s, "");
                    self.write_plain(&status);
                }
                self.write_plain(line);
            }
        }
    }
}

/// Bar position of a quantity: micro-units, clamped at 0.
fn to_bar(x: f64) -> u64 {
    // Saturating float-to-int cast: NaN gives 0, huge values u64::MAX.
    (x.max(0.0) * BAR_SCALE).round() as u64
}

/// The bar style for `unit`; `{value}`, `{target}` and `{eta}` are our keys.
fn bar_style(unit: Unit, eta: Arc<AtomicU64>, has_target: bool) -> ProgressStyle {
    let template = if has_target {
        format!(
            "{{prefix}} [{{elapsed_precise}}] {{wide_bar}} {}={{value}}/{{target}} ({{percent}}%) ETA {{eta}} | {{msg}}",
            unit.symbol()
        )
    } else {
        format!(
            "{{prefix}} [{{elapsed_precise}}] {{spinner}} {}={{value}} | {{msg}}",
            unit.symbol()
        )
    };
    let style =
        ProgressStyle::with_template(&template).unwrap_or_else(|_| ProgressStyle::default_bar());
    style
        .with_key("value", |s: &ProgressState, w: &mut dyn std::fmt::Write| {
            let target = s.len().map(|l| l as f64 / BAR_SCALE);
            let _ = w.write_str(&fmt_value(s.pos() as f64 / BAR_SCALE, target));
        })
        .with_key(
            "target",
            |s: &ProgressState, w: &mut dyn std::fmt::Write| {
                let _ = match s.len() {
                    Some(l) => w.write_str(&fmt_target(l as f64 / BAR_SCALE)),
                    None => w.write_str("?"),
                };
            },
        )
        .with_key(
            "eta",
            move |_: &ProgressState, w: &mut dyn std::fmt::Write| {
                let e = eta.load(Ordering::Relaxed);
                let _ = if e == ETA_UNKNOWN {
                    w.write_str("?")
                } else {
                    w.write_str(&fmt_duration(Duration::from_secs(e)))
                };
            },
        )
}

/// The rate of a quantity over the recent window, per wall second.
///
/// `history` holds `(wall seconds, value)` pairs, oldest first; `now` is the
/// current pair. The window starts at the newest sample that is at least
/// `min_secs` older than `now` **and** at least `min_progress` behind it;
/// if none is, at the oldest sample. `None` if the window is shorter than
/// half a second or the quantity did not grow over it.
pub fn recent_rate(
    history: &[(f64, f64)],
    now: (f64, f64),
    min_progress: f64,
    min_secs: f64,
) -> Option<f64> {
    let (t1, v1) = now;
    let start = history
        .iter()
        .rev()
        .find(|&&(t, v)| t1 - t >= min_secs && v1 - v >= min_progress)
        .or_else(|| history.first())?;
    let (t0, v0) = *start;
    let dt = t1 - t0;
    let dv = v1 - v0;
    (dt >= 0.5 && dv > 0.0 && dv.is_finite()).then(|| dv / dt)
}

/// Seconds left to reach `target` from `value` at `rate` per second.
fn eta_seconds(value: f64, target: f64, rate: f64) -> Option<f64> {
    if value >= target {
        return Some(0.0);
    }
    let e = (target - value) / rate;
    (rate > 0.0 && e.is_finite()).then_some(e)
}

/// One plain progress line (no newline):
/// `[progress] LABEL QUANTITY=VALUE/TARGET (P%) elapsed=E eta=R MSG`.
///
/// `quantity` is `"strain"` or `"t"`; `rate` is the recent rate of the
/// quantity per wall second (see [`recent_rate`]); without a rate, or
/// without a target, the ETA is `?`. The value is shown to about 10⁻⁴ of the
/// target, trailing zeros dropped; durations as `42s`, `1m12s`, `2h13m`,
/// `3d4h`. Without a target the part after `/` and the percentage are left
/// out; an empty `msg` leaves no trailing space.
pub fn format_plain_line(
    label: &str,
    quantity: &str,
    value: f64,
    target: Option<f64>,
    elapsed: Duration,
    rate: Option<f64>,
    msg: &str,
) -> String {
    let mut s = String::with_capacity(96 + msg.len());
    s.push_str("[progress]");
    if !label.is_empty() {
        s.push(' ');
        s.push_str(label);
    }
    let _ = write!(s, " {quantity}={}", fmt_value(value, target));
    match target {
        Some(t) => {
            let eta = rate
                .and_then(|r| eta_seconds(value, t, r))
                .map_or_else(|| "?".to_owned(), |e| fmt_duration(secs(e)));
            let _ = write!(
                s,
                "/{} ({:.1}%) elapsed={} eta={eta}",
                fmt_target(t),
                100.0 * value / t,
                fmt_duration(elapsed)
            );
        }
        None => {
            let _ = write!(s, " elapsed={}", fmt_duration(elapsed));
        }
    }
    if !msg.is_empty() {
        s.push(' ');
        s.push_str(msg);
    }
    s
}

/// A value with about 10⁻⁴ of the target's resolution (4 decimals without a
/// target), trailing zeros and a trailing dot removed.
fn fmt_value(value: f64, target: Option<f64>) -> String {
    if !value.is_finite() {
        return format!("{value}");
    }
    let decimals = match target {
        Some(t) if t.is_finite() && t > 0.0 => {
            (-(t * 1e-4).log10()).ceil().clamp(0.0, 12.0) as usize
        }
        _ => 4,
    };
    let mut s = format!("{value:.decimals$}");
    if s.contains('.') {
        let trimmed = s.trim_end_matches('0').trim_end_matches('.').len();
        s.truncate(trimmed);
    }
    if s == "-0" {
        s = "0".to_owned();
    }
    s
}

/// A target as a person wrote it: `200`, `0.05`, `1e12`.
fn fmt_target(t: f64) -> String {
    let a = t.abs();
    if t.is_finite() && (a == 0.0 || (1e-4..1e9).contains(&a)) {
        format!("{t}")
    } else {
        format!("{t:e}")
    }
}

/// Seconds as a [`Duration`], saturating: negative or NaN is zero, beyond
/// `Duration::MAX` (an ETA of a run that will never end) is `Duration::MAX`.
fn secs(s: f64) -> Duration {
    Duration::try_from_secs_f64(s.max(0.0)).unwrap_or(if s > 0.0 {
        Duration::MAX
    } else {
        Duration::ZERO
    })
}

/// `42s`, `1m12s`, `2h13m`, `3d4h`; above 999 days `>999d`.
pub fn fmt_duration(d: Duration) -> String {
    let s = d.as_secs();
    if s < 60 {
        format!("{s}s")
    } else if s < 3600 {
        format!("{}m{}s", s / 60, s % 60)
    } else if s < 86_400 {
        format!("{}h{}m", s / 3600, (s % 3600) / 60)
    } else if s < 1000 * 86_400 {
        format!("{}d{}h", s / 86_400, (s % 86_400) / 3600)
    } else {
        ">999d".to_owned()
    }
}

/// A bar counting `len` items (the points of `sweep run`), on stderr when it
/// is a terminal (indicatif's own judgement, as for [`Progress`]); `None`
/// otherwise, where the per-item lines are the progress.
pub fn count_bar(label: &str, len: u64) -> Option<ProgressBar> {
    let target = ProgressDrawTarget::stderr();
    if target.is_hidden() {
        return None;
    }
    let bar = ProgressBar::with_draw_target(Some(len), target);
    let style = ProgressStyle::with_template(
        "{prefix} [{elapsed_precise}] {wide_bar} {pos}/{len} points ETA {eta} | {msg}",
    )
    .unwrap_or_else(|_| ProgressStyle::default_bar());
    bar.set_style(style);
    bar.set_prefix(label.to_string());
    Some(bar)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A writer into a shared buffer, to read back what `Progress` wrote.
    #[derive(Clone, Default)]
    struct Shared(Arc<Mutex<Vec<u8>>>);

    impl Write for Shared {
        fn write(&mut self, b: &[u8]) -> io::Result<usize> {
            self.0.lock().expect("lock").extend_from_slice(b);
            Ok(b.len())
        }
        fn flush(&mut self) -> io::Result<()> {
            Ok(())
        }
    }

    impl Shared {
        fn text(&self) -> String {
            String::from_utf8(self.0.lock().expect("lock").clone()).expect("utf8")
        }
    }

    const LABEL: &str = "rho=0.8400 sigma=1e-4";

    #[test]
    fn plain_line_exact() {
        // 198.14 strain left at 198.14/7980 per second: 7980 s = 2h13m.
        let line = format_plain_line(
            LABEL,
            "strain",
            1.86,
            Some(200.0),
            Duration::from_secs(72),
            Some(198.14 / 7980.0),
            "eta_inv≈3.0e-2 p≈1.2e-3",
        );
        assert_eq!(
            line,
            "[progress] rho=0.8400 sigma=1e-4 strain=1.86/200 (0.9%) elapsed=1m12s eta=2h13m eta_inv≈3.0e-2 p≈1.2e-3"
        );
    }

    #[test]
    fn plain_line_variants() {
        let f = |q, v, t, e, r, m| format_plain_line(LABEL, q, v, t, Duration::from_secs(e), r, m);
        // No rate yet: ETA unknown; no message: no trailing space.
        assert_eq!(
            f("strain", 0.0, Some(200.0), 3, None, ""),
            "[progress] rho=0.8400 sigma=1e-4 strain=0/200 (0.0%) elapsed=3s eta=?"
        );
        // Time-limited run; value shown to 1e-4 of the target.
        assert_eq!(
            f("t", 12_345.678, Some(1e5), 4000, Some(10.0), "x"),
            "[progress] rho=0.8400 sigma=1e-4 t=12346/100000 (12.3%) elapsed=1h6m eta=2h26m x"
        );
        // Small target, days of ETA, trailing zeros dropped.
        assert_eq!(
            f("strain", 0.0125, Some(0.05), 90_000, Some(1e-7), ""),
            "[progress] rho=0.8400 sigma=1e-4 strain=0.0125/0.05 (25.0%) elapsed=1d1h eta=4d8h"
        );
        // Done (or overshot): ETA 0s. A stalled run (rate 0): ETA ?.
        assert_eq!(
            f("strain", 200.5, Some(200.0), 59, Some(1.0), ""),
            "[progress] rho=0.8400 sigma=1e-4 strain=200.5/200 (100.2%) elapsed=59s eta=0s"
        );
        assert_eq!(
            f("strain", 5.0, Some(200.0), 60, Some(0.0), ""),
            "[progress] rho=0.8400 sigma=1e-4 strain=5/200 (2.5%) elapsed=1m0s eta=?"
        );
        // No target at all.
        assert_eq!(
            f("strain", 1.23456789, None, 10, Some(1.0), "m"),
            "[progress] rho=0.8400 sigma=1e-4 strain=1.2346 elapsed=10s m"
        );
        assert_eq!(
            format_plain_line("", "strain", 1.0, Some(2.0), Duration::ZERO, None, ""),
            "[progress] strain=1/2 (50.0%) elapsed=0s eta=?"
        );
    }

    /// A run that will never end has an ETA beyond `Duration::MAX`: the
    /// plain line says `>999d` instead of panicking (it did, and a SIGTERM
    /// then exited 1, not 3).
    #[test]
    fn an_endless_eta_does_not_panic() {
        let line = format_plain_line(
            "",
            "strain",
            0.0,
            Some(5.0),
            Duration::ZERO,
            Some(1e-300),
            "",
        );
        assert!(line.ends_with("eta=>999d"), "{line}");
        assert_eq!(secs(f64::NAN), Duration::ZERO);
        assert_eq!(secs(-1.0), Duration::ZERO);
        assert_eq!(secs(f64::INFINITY), Duration::MAX);
    }

    #[test]
    fn durations() {
        let d = |s| fmt_duration(Duration::from_secs(s));
        assert_eq!(d(0), "0s");
        assert_eq!(d(59), "59s");
        assert_eq!(d(60), "1m0s");
        assert_eq!(d(3599), "59m59s");
        assert_eq!(d(3600), "1h0m");
        assert_eq!(d(86_399), "23h59m");
        assert_eq!(d(86_400 * 3 + 3600 * 4 + 5), "3d4h");
        assert_eq!(d(86_400 * 1000), ">999d");
    }

    #[test]
    fn rate_uses_recent_window_not_start() {
        // Slow for the first 1000 s (0.01/s), then fast (0.1/s) until t=2000.
        let mut h = Vec::new();
        for i in 0..=2000 {
            let t = f64::from(i);
            let v = if t <= 1000.0 {
                0.01 * t
            } else {
                10.0 + 0.1 * (t - 1000.0)
            };
            h.push((t, v));
        }
        let now = *h.last().unwrap();
        // Window: last 10% of a target of 200 = 20 strain = last 200 s.
        let r = recent_rate(&h[..h.len() - 1], now, 20.0, 60.0).unwrap();
        assert!((r - 0.1).abs() < 1e-12, "{r}");
        // With a minimum of 1500 s the window reaches into the slow part.
        let r = recent_rate(&h[..h.len() - 1], now, 20.0, 1500.0).unwrap();
        assert!((r - (110.0 - 5.0) / 1500.0).abs() < 1e-12, "{r}");
        // Not enough history for the window: from the oldest sample.
        let r = recent_rate(&h[1990..2000], now, 20.0, 60.0).unwrap();
        assert!((r - 0.1).abs() < 1e-12, "{r}");
        // Nothing yet, too short, or no progress.
        assert_eq!(recent_rate(&[], now, 20.0, 60.0), None);
        assert_eq!(recent_rate(&[(0.0, 0.0)], (0.1, 1.0), 0.1, 0.0), None);
        assert_eq!(recent_rate(&[(0.0, 1.0)], (10.0, 1.0), 0.1, 0.0), None);
    }

    #[test]
    fn zero_interval_writes_a_line_per_update() {
        let buf = Shared::default();
        let mut p = Progress::to_writer(
            LABEL,
            Some(2.0),
            None,
            Box::new(buf.clone()),
            Duration::ZERO,
        );
        assert!(!p.is_tty());
        let calls = std::cell::Cell::new(0);
        let msg = || {
            calls.set(calls.get() + 1);
            format!("eta_inv≈{:.1e}", 0.03)
        };
        for i in 0..5 {
            p.update(0.4 * f64::from(i), f64::from(i), &msg);
        }
        p.println("checkpoint saved at γ=1.6");
        p.finish("done: γ=1.6");
        p.update(9.0, 9.0, &msg); // ignored after finish
        let text = buf.text();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 8, "{text}");
        assert_eq!(calls.get(), 5);
        for (i, l) in lines[..5].iter().enumerate() {
            let v = fmt_value(0.4 * i as f64, Some(2.0));
            let pct = format!("({:.1}%)", 20.0 * i as f64);
            assert!(
                l.starts_with(&format!(
                    "[progress] {LABEL} strain={v}/2 {pct} elapsed=0s eta="
                )),
                "{l}"
            );
            assert!(l.ends_with(" eta_inv≈3.0e-2"), "{l}");
        }
        assert_eq!(lines[5], "checkpoint saved at γ=1.6");
        assert!(lines[6].starts_with("[progress] rho=0.8400 sigma=1e-4 strain=1.6/2 (80.0%)"));
        assert_eq!(lines[7], "done: γ=1.6");
    }

    #[test]
    fn interval_limits_lines_and_time_limit_switches_unit() {
        let buf = Shared::default();
        let mut p = Progress::to_writer(
            LABEL,
            Some(200.0),
            Some(1000.0),
            Box::new(buf.clone()),
            Duration::from_secs(3600),
        );
        for i in 1..100_000 {
            // Time is further along than strain: progress is shown in t.
            p.update(1e-4 * f64::from(i), 0.01 * f64::from(i), &|| String::new());
        }
        let text = buf.text();
        // Only the first update printed (the interval is an hour).
        assert_eq!(text.lines().count(), 1, "{text}");
        assert!(
            text.starts_with("[progress] rho=0.8400 sigma=1e-4 t=0/1000 (0.0%)"),
            "{text}"
        );
        p.finish("stopped");
        let text = buf.text();
        let last = text.lines().nth(1).unwrap();
        assert!(last.contains(" t="), "{last}");
    }

    /// Slow steps (2 ms each): the stride stays small, so lines still come
    /// about every `interval` (here 150 ms over about 0.6 s).
    #[test]
    fn slow_steps_still_print_on_time() {
        let buf = Shared::default();
        let mut p = Progress::to_writer(
            LABEL,
            Some(1.0),
            None,
            Box::new(buf.clone()),
            Duration::from_millis(150),
        );
        for i in 0..300 {
            std::thread::sleep(Duration::from_millis(2));
            p.update(f64::from(i) / 300.0, 0.0, &String::new);
        }
        let n = buf.text().lines().count();
        assert!((3..=10).contains(&n), "{n} lines:\n{}", buf.text());
        assert!(p.stride < 200, "stride {}", p.stride);
    }

    #[test]
    fn history_is_bounded() {
        let mut p =
            Progress::to_writer(LABEL, Some(1.0), None, Box::new(io::sink()), Duration::ZERO);
        let t0 = Instant::now();
        let mut now = t0;
        for i in 0..(3 * HISTORY_CAP) {
            now += SAMPLE_PERIOD * 4;
            p.record(
                now,
                Sample {
                    wall: i as f64,
                    strain: 0.0,
                    time: 0.0,
                },
            );
        }
        assert!(p.history.len() <= HISTORY_CAP);
        assert!(p.sample_period > SAMPLE_PERIOD);
        assert_eq!(p.history[0].wall, 0.0);
    }

    /// The per-call cost of `update` when nothing is shown, against one
    /// `Instant::now()` for scale. Best of five rounds of 20 M calls.
    #[test]
    fn update_is_cheap() {
        let mut p = Progress::to_writer(
            LABEL,
            Some(1e9),
            None,
            Box::new(io::sink()),
            Duration::from_secs(3600),
        );
        const N: u32 = 20_000_000;
        let mut best = f64::INFINITY;
        for _ in 0..5 {
            let t = Instant::now();
            for i in 0..N {
                let g = std::hint::black_box(f64::from(i) * 1e-6);
                p.update(g, g, &|| String::from("never built"));
            }
            best = best.min(t.elapsed().as_secs_f64() * 1e9 / f64::from(N));
        }
        let t = Instant::now();
        for _ in 0..1_000_000 {
            std::hint::black_box(Instant::now());
        }
        let now_ns = t.elapsed().as_secs_f64() * 1e9 / 1e6;
        eprintln!(
            "update(): {best:.2} ns/call (stride {}), Instant::now(): {now_ns:.1} ns",
            p.stride
        );
        assert!(best < 50.0, "update() costs {best:.1} ns per call");
        assert!(p.stride > 1000, "stride {}", p.stride);
    }

    #[test]
    fn bar_positions() {
        assert_eq!(to_bar(1.86), 1_860_000);
        assert_eq!(to_bar(-0.5), 0);
        assert_eq!(to_bar(f64::NAN), 0);
        assert_eq!(to_bar(200.0), 200_000_000);
        assert_eq!(fmt_target(1e12), "1e12");
        assert_eq!(fmt_target(0.05), "0.05");
        assert_eq!(fmt_value(-0.00001, Some(200.0)), "0");
    }
}
