//! Statistics of a run: honest error bars for correlated time series, a drift
//! test for stationarity, and the transverse velocity correlation g(x) with the
//! correlation length xi (Olsson & Teitel, PRL 99, 178001 (2007), Fig. 4).
//!
//! This module owns:
//!
//! - [`Blocking`], a streaming Flyvbjerg–Petersen blocking accumulator with
//!   O(log n) memory whose plateau is chosen by the criterion of Wolff (2004)
//!   and Lee et al. (2011) as implemented in pyblock's `find_optimal_block`,
//!   and the slice helper [`blocking_error`];
//! - [`stationarity`], a trend test on batch means (Student t) that warns
//!   when a time series is not stationary;
//! - [`Gx`], the accumulator of g(x) = <v_y(r_i) v_y(r_i + x xhat)> under
//!   Lees–Edwards boundaries, with jackknife error bars, and the position of
//!   its minimum, xi, with a bootstrap error bar.
//!
//! Every accumulator is `Serialize + Deserialize + Clone + PartialEq` and holds
//! only integers and finite `f64`s, so a checkpoint written in the middle of a
//! run and read back continues bit for bit as if never interrupted — provided
//! the format round-trips `f64` exactly (with `serde_json` that needs its
//! `float_roundtrip` feature; without it the parser may be one ulp off).

use rand_core::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};
use shearjam_kernel::{periodic_difference_f64, wrap_into_box};

// ---------------------------------------------------------------------------
// Blocking
// ---------------------------------------------------------------------------

/// Fewest blocks the chosen blocking level must hold for the estimate to be
/// called converged.
///
/// With `n_b` blocks the error bar itself is uncertain by about
/// `1 / sqrt(2 (n_b - 1))`, 18% at 16 blocks. Under the plateau criterion (see
/// [`Blocking::error`]) the chosen level has `n_b ~ (n / (sqrt(8) tau_int))^(2/3)`
/// blocks, so 16 blocks need a series of at least about `180 tau_int` samples.
pub const MIN_BLOCKS: u64 = 16;

/// One level of the blocking pyramid: the completed blocks of `2^k` samples.
///
/// The blocks' means are accumulated with Welford's update (running mean and
/// sum of squared deviations), which carries the same information as a running
/// sum and sum of squares but does not cancel catastrophically when the mean is
/// much larger than the spread (an energy per particle, a pressure).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
struct Level {
    /// Completed blocks at this level.
    n: u64,
    /// Mean of the completed blocks' means.
    mean: f64,
    /// Sum of squared deviations of the blocks' means from `mean`.
    m2: f64,
    /// A completed block waiting for its partner to form a block of the next
    /// level.
    pending: Option<f64>,
}

impl Level {
    fn add(&mut self, x: f64) {
        self.n += 1;
        let d = x - self.mean;
        self.mean += d / self.n as f64;
        self.m2 += d * (x - self.mean);
    }
}

/// Streaming Flyvbjerg–Petersen blocking analysis of one time series.
///
/// Level `k` holds the blocks of `2^k` consecutive samples, starting at the
/// first sample; a trailing incomplete block is left out, exactly as in
/// pyblock's `reblock` (which drops the odd point at each halving). Memory is
/// O(log2 n): per level a block count, the Welford mean and squared-deviation
/// sum of the block means, and the pending half of the next level's block.
/// Each push costs amortised O(1).
///
/// Non-finite samples poison the estimate (it becomes NaN); the caller decides
/// what to feed it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct Blocking {
    levels: Vec<Level>,
}

/// The statistics of one blocking level, as shown in a blocking plot.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BlockLevel {
    /// The level k.
    pub level: u32,
    /// Samples per block, 2^k.
    pub block_size: u64,
    /// Completed blocks at this level, floor(n / 2^k).
    pub n_blocks: u64,
    /// Standard error of the mean estimated from the blocks' means:
    /// sqrt(s^2 / n_blocks) with s^2 the unbiased (n_blocks - 1) variance of
    /// the block means.
    pub error: f64,
    /// Uncertainty of `error` for Gaussian block means:
    /// `error / sqrt(2 (n_blocks - 1))`.
    pub error_of_error: f64,
}

/// The result of a blocking analysis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BlockingEstimate {
    /// Mean of all samples.
    pub mean: f64,
    /// Standard error of the mean at the chosen level.
    pub error: f64,
    /// Uncertainty of `error` (Gaussian estimate at the chosen level).
    pub error_of_error: f64,
    /// Integrated autocorrelation time in samples, in the convention where
    /// `var(mean) = 2 tau_int var(x) / n` (white noise: 1/2; AR(1) with
    /// coefficient a: (1 + a) / (2 (1 - a))). Estimated as
    /// `(error / naive_error)^2 / 2` with `naive_error` the level-0 error.
    pub tau_int: f64,
    /// Effective number of independent samples, `n / (2 tau_int)`.
    pub n_eff: f64,
    /// The chosen level k.
    pub level: u32,
    /// Samples per block at the chosen level, 2^k.
    pub block_size: u64,
    /// Completed blocks at the chosen level.
    pub n_blocks: u64,
    /// Whether a plateau was reached: the criterion of [`Blocking::error`] holds
    /// at a level with at least [`MIN_BLOCKS`] blocks. When false, `error` is a
    /// lower bound (the largest error among the levels with at least
    /// [`MIN_BLOCKS`] blocks, or the naive error if there are none) and more
    /// data are needed.
    pub converged: bool,
}

impl Blocking {
    /// An empty accumulator.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds one sample.
    pub fn push(&mut self, x: f64) {
        let mut v = x;
        let mut k = 0;
        loop {
            if k == self.levels.len() {
                self.levels.push(Level::default());
            }
            let lvl = &mut self.levels[k];
            lvl.add(v);
            match lvl.pending.take() {
                None => {
                    lvl.pending = Some(v);
                    return;
                }
                Some(p) => {
                    v = 0.5 * (p + v);
                    k += 1;
                }
            }
        }
    }

    /// Number of samples pushed.
    pub fn count(&self) -> u64 {
        self.levels.first().map_or(0, |l| l.n)
    }

    /// Mean of the samples pushed, `None` when there are none.
    pub fn mean(&self) -> Option<f64> {
        self.levels.first().map(|l| l.mean)
    }

    /// The statistics of every level with at least two blocks, from level 0 up.
    pub fn levels(&self) -> Vec<BlockLevel> {
        self.levels
            .iter()
            .enumerate()
            .take_while(|(_, l)| l.n >= 2)
            .map(|(k, l)| {
                let nb = l.n as f64;
                let error = (l.m2 / (nb - 1.0) / nb).sqrt();
                BlockLevel {
                    level: k as u32,
                    block_size: 1u64 << k,
                    n_blocks: l.n,
                    error,
                    error_of_error: error / (2.0 * (nb - 1.0)).sqrt(),
                }
            })
            .collect()
    }

    /// The blocking estimate of the mean and its error; `None` with fewer than
    /// two samples.
    ///
    /// The level is chosen by pyblock's `find_optimal_block` (Wolff, Comput.
    /// Phys. Commun. 156, 143 (2004), Eq. 47; Lee et al., Phys. Rev. E 83,
    /// 066706 (2011), Eq. 14): with `n` the number of samples, `SE(k)` the
    /// standard error at level k (blocks of `B = 2^k` samples) and `SE(0)` the
    /// naive one, the chosen level is the **smallest** k among the levels with
    /// at least two blocks such that
    ///
    /// `B^3 > 2 n (SE(k) / SE(0))^4`,
    ///
    /// i.e. `B^3 > 2 n (2 tau_int)^2`, the block length that balances the bias
    /// of too short blocks against the noise of too few. The estimate is
    /// `converged` when that level exists and holds at least [`MIN_BLOCKS`]
    /// blocks; otherwise see [`BlockingEstimate::converged`]. A constant series
    /// has zero error and is converged once it has [`MIN_BLOCKS`] samples.
    pub fn error(&self) -> Option<BlockingEstimate> {
        let n = self.count();
        if n < 2 {
            return None;
        }
        let stats = self.levels();
        let mean = self.levels[0].mean;
        let nf = n as f64;
        let se0 = stats[0].error;
        let make = |l: &BlockLevel, converged: bool| {
            let tau_int = if se0 > 0.0 {
                0.5 * (l.error / se0).powi(2)
            } else {
                0.5
            };
            BlockingEstimate {
                mean,
                error: l.error,
                error_of_error: l.error_of_error,
                tau_int,
                n_eff: nf / (2.0 * tau_int),
                level: l.level,
                block_size: l.block_size,
                n_blocks: l.n_blocks,
                converged,
            }
        };
        if se0 == 0.0 {
            return Some(make(&stats[0], n >= MIN_BLOCKS));
        }
        let wanted = stats.iter().find(|l| {
            let b = l.block_size as f64;
            b * b * b > 2.0 * nf * (l.error / se0).powi(4)
        });
        if let Some(l) = wanted.filter(|l| l.n_blocks >= MIN_BLOCKS) {
            return Some(make(l, true));
        }
        let fallback = stats
            .iter()
            .filter(|l| l.n_blocks >= MIN_BLOCKS)
            .fold(None::<&BlockLevel>, |best, l| match best {
                Some(b) if b.error >= l.error => Some(b),
                _ => Some(l),
            })
            .unwrap_or(&stats[0]);
        Some(make(fallback, false))
    }
}

/// Blocking analysis of a whole series: the same as pushing every element into
/// a [`Blocking`] and calling [`Blocking::error`].
pub fn blocking_error(series: &[f64]) -> Option<BlockingEstimate> {
    let mut b = Blocking::new();
    for &x in series {
        b.push(x);
    }
    b.error()
}

// ---------------------------------------------------------------------------
// Stationarity
// ---------------------------------------------------------------------------

/// Batches of the drift test [`stationarity`].
pub const DRIFT_BATCHES: usize = 16;

/// The drift (a t statistic with `DRIFT_BATCHES - 2 = 14` degrees of
/// freedom) above which [`stationarity`] calls a series not stationary: the
/// two-sided 0.5% point of Student's t with 14 degrees of freedom. Batch
/// means correlated over a few batches raise the false-alarm rate above
/// 0.5%; the calibration tests keep it below 5% down to batches of about
/// three correlation times.
pub const DRIFT_THRESHOLD: f64 = 3.326;

/// The result of the drift test [`stationarity`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Stationarity {
    /// The fitted linear trend of the batch means over its standard error
    /// (a t statistic; 0 for a constant series, NaN for one shorter than
    /// `2 DRIFT_BATCHES` samples).
    pub drift_sigma: f64,
    /// `|drift_sigma| < DRIFT_THRESHOLD`; false for a series too short to tell.
    pub stationary: bool,
    /// The total change of the fitted trend over the series, in the series'
    /// units.
    pub drift: f64,
    /// Whether the batches are long enough for the test to hold: the
    /// blocking estimate of the whole series converged and its correlation
    /// time is below a tenth of a batch. When false, batch means correlated
    /// with each other make false alarms more frequent.
    pub converged: bool,
}

/// Tests a time series for drift, to warn that it is not stationary.
///
/// The caller passes the series *after* discarding its transient. The
/// series is cut into [`DRIFT_BATCHES`] equal batches (the remainder, fewer
/// than 16 samples, dropped at the start), and a straight line is fitted to
/// the batch means against the batch number by least squares. `drift_sigma`
/// is its slope over the slope's standard error from the residuals: for a
/// stationary series whose correlation time is short against a batch, the
/// batch means are independent and Gaussian and `drift_sigma` is Student-t
/// with 14 degrees of freedom, so [`DRIFT_THRESHOLD`] gives false alarms
/// 0.5% of the time. The residuals are taken about the line, so a drift does
/// not inflate its own error (a first-against-last-quarter comparison with
/// errors from the blocks would).
pub fn stationarity(series: &[f64]) -> Stationarity {
    let k = DRIFT_BATCHES;
    let n = series.len();
    let l = n / k;
    if l < 2 {
        return Stationarity {
            drift_sigma: f64::NAN,
            stationary: false,
            drift: f64::NAN,
            converged: false,
        };
    }
    let start = n - k * l;
    let means: Vec<f64> = series[start..]
        .chunks_exact(l)
        .map(|c| c.iter().sum::<f64>() / l as f64)
        .collect();
    let kf = k as f64;
    let xbar = (kf - 1.0) / 2.0;
    let ybar = means.iter().sum::<f64>() / kf;
    let sxx: f64 = (0..k).map(|i| (i as f64 - xbar).powi(2)).sum();
    let sxy: f64 = means
        .iter()
        .enumerate()
        .map(|(i, m)| (i as f64 - xbar) * (m - ybar))
        .sum();
    let slope = sxy / sxx;
    let rss: f64 = means
        .iter()
        .enumerate()
        .map(|(i, m)| (m - ybar - slope * (i as f64 - xbar)).powi(2))
        .sum();
    let se = (rss / (kf - 2.0) / sxx).sqrt();
    let drift_sigma = if slope == 0.0 { 0.0 } else { slope / se };
    let whole = blocking_error(series);
    let converged = whole.is_some_and(|e| e.converged && e.tau_int <= 0.1 * l as f64);
    Stationarity {
        drift_sigma,
        stationary: drift_sigma.abs() < DRIFT_THRESHOLD,
        drift: slope * kf,
        converged,
    }
}

// ---------------------------------------------------------------------------
// g(x) and xi
// ---------------------------------------------------------------------------

/// Number of complete sample blocks [`Gx`] keeps at least (once it has that many
/// samples); it merges neighbouring blocks in pairs when it reaches twice this
/// many, so it always holds between 32 and 63 complete blocks.
pub const GX_MIN_BLOCKS: usize = 32;

/// Strips of g(x)'s sample per unit of work ([`Gx::add_sample_on`]).
pub const GX_STRIPS_PER_JOB: usize = 8;

/// The sums of one block of consecutive samples.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct GxBlock {
    /// Samples in this block.
    samples: u64,
    /// Sum of v_y^2 over particles and samples.
    self_sum: f64,
    /// Particles summed in `self_sum`.
    self_count: u64,
    /// Per bin: sum of v_y,i v_y,j over the pairs (each unordered pair once).
    pair_sum: Vec<f64>,
    /// Per bin: pairs counted.
    pair_count: Vec<u64>,
}

impl GxBlock {
    fn new(n_bins: usize) -> Self {
        Self {
            samples: 0,
            self_sum: 0.0,
            self_count: 0,
            pair_sum: vec![0.0; n_bins],
            pair_count: vec![0; n_bins],
        }
    }

    fn add(&mut self, other: &GxBlock) {
        self.samples += other.samples;
        self.self_sum += other.self_sum;
        self.self_count += other.self_count;
        for (a, b) in self.pair_sum.iter_mut().zip(&other.pair_sum) {
            *a += b;
        }
        for (a, b) in self.pair_count.iter_mut().zip(&other.pair_count) {
            *a += b;
        }
    }

    /// g(x)/g(0) per bin: (pair_sum / pair_count) / (self_sum / self_count);
    /// `None` for a bin without pairs or when g(0) is not positive.
    fn curve(&self) -> Vec<Option<f64>> {
        let g0 = self.self_sum / self.self_count as f64;
        self.pair_sum
            .iter()
            .zip(&self.pair_count)
            .map(|(&s, &c)| {
                let g = (s / c as f64) / g0;
                (c > 0 && g0 > 0.0 && g.is_finite()).then_some(g)
            })
            .collect()
    }
}

/// One point of the normalised transverse velocity correlation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct GxPoint {
    /// Bin centre, `(b + 1/2) * bin_width`.
    pub x: f64,
    /// g(x)/g(0); NaN for a bin without pairs.
    pub g: f64,
    /// Jackknife error of `g` over the sample blocks; infinite with fewer than
    /// two complete blocks or when a jackknife replica has no pairs in the bin,
    /// NaN for a bin without pairs.
    pub err: f64,
    /// Pairs counted in the bin over all samples.
    pub pairs: u64,
}

/// Accumulator of the transverse velocity correlation
/// `g(x) = <v_y(r_i) v_y(r_i + x xhat)>` along the flow direction, averaged
/// over particles and samples (the paper's Fig. 4 inset), and of the
/// correlation length xi, the position of the minimum of g(x)/g(0).
///
/// A pair (i, j) enters when its Lees–Edwards minimum-image height difference
/// `dy = [y_j - y_i]_Ly` satisfies `|dy| < slab / 2`; its lab separation along
/// the flow is `dx = [x_j - x_i + gamma dy]_Lx`, both wrapped into (-L/2, L/2],
/// and it is binned by `|dx|` into `n_bins` bins of width `(Lx/2) / n_bins`
/// covering [0, Lx/2] (|dx| = Lx/2 exactly goes to the last bin). Each bin
/// holds the sum of v_y,i v_y,j and the pair count; g(0) = <v_y^2> is the self
/// term. The estimator is the ratio of sums over all samples,
/// `g_b / g(0) = (S_b / C_b) / (S_0 / N_0)`.
///
/// Error bars: the samples are grouped into consecutive blocks of equal length
/// (a power of two); whenever 64 complete blocks exist they are merged in
/// pairs, so there are always between [`GX_MIN_BLOCKS`] and 63 of them once
/// there are 32 samples (memory O(64 n_bins)). Errors of g are delete-one-block
/// jackknife errors over the complete blocks, the error of xi a bootstrap over
/// the same blocks (see [`Gx::xi`]; the incomplete newest block, fewer samples
/// than one block and so at most 1/33 of the data, counts in the central
/// values only),
/// which are honest as long as one block — at least 1/64 of the run — is much
/// longer than the correlation time of the samples.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Gx {
    lx: f64,
    n_bins: usize,
    slab: f64,
    /// Samples per complete block.
    block_len: u64,
    /// Complete blocks, oldest first.
    blocks: Vec<GxBlock>,
    /// The block being filled.
    current: GxBlock,
}

impl Gx {
    /// An empty accumulator for a box of width `lx`, with `n_bins` bins over
    /// separations 0..lx/2 and pairs within a height window `slab`.
    ///
    /// # Panics
    ///
    /// If `lx` or `slab` is not positive and finite, or `n_bins < 3` (a
    /// minimum needs two neighbours).
    pub fn new(lx: f64, n_bins: usize, slab: f64) -> Self {
        assert!(lx.is_finite() && lx > 0.0, "Gx: lx must be positive");
        assert!(slab.is_finite() && slab > 0.0, "Gx: slab must be positive");
        assert!(n_bins >= 3, "Gx: need at least 3 bins");
        Self {
            lx,
            n_bins,
            slab,
            block_len: 1,
            blocks: Vec::new(),
            current: GxBlock::new(n_bins),
        }
    }

    /// Box width the bins were laid out for.
    pub fn lx(&self) -> f64 {
        self.lx
    }

    /// Number of bins.
    pub fn n_bins(&self) -> usize {
        self.n_bins
    }

    /// Height window of the pairs.
    pub fn slab(&self) -> f64 {
        self.slab
    }

    /// Bin width, `(lx / 2) / n_bins`.
    pub fn bin_width(&self) -> f64 {
        0.5 * self.lx / self.n_bins as f64
    }

    /// Samples added so far.
    pub fn samples(&self) -> u64 {
        self.blocks.iter().map(|b| b.samples).sum::<u64>() + self.current.samples
    }

    /// Adds one configuration: reduced coordinates `x` in [0, lx), `y` in
    /// [0, ly), strain `gamma`, transverse velocities `vy`.
    ///
    /// Cost O(N * N_slab), with N_slab ~ N * slab / ly the particles in a
    /// particle's height window: the particles are sorted into horizontal
    /// strips of height `ly / floor(ly / slab) >= slab`, and only pairs in the
    /// same or adjacent strips (periodically in y) are examined. With fewer
    /// than three strips every pair is examined.
    ///
    /// # Panics
    ///
    /// If the slices differ in length, `ly` is not positive, or `lx` differs
    /// from the width given to [`Gx::new`] (beyond a relative 1e-12).
    pub fn add_sample(&mut self, lx: f64, ly: f64, gamma: f64, x: &[f64], y: &[f64], vy: &[f64]) {
        self.add_sample_on(None, lx, ly, gamma, x, y, vy)
    }

    /// [`Self::add_sample`], the strips shared among `pool`'s threads
    /// (with `None`, on this thread). The strips are taken in fixed groups
    /// of [`GX_STRIPS_PER_JOB`], each group's sums made from zero and the
    /// groups' sums added in order: the same bits on any number of threads.
    ///
    /// # Panics
    ///
    /// As [`Self::add_sample`].
    #[allow(clippy::too_many_arguments)]
    pub fn add_sample_on(
        &mut self,
        pool: Option<&rayon::ThreadPool>,
        lx: f64,
        ly: f64,
        gamma: f64,
        x: &[f64],
        y: &[f64],
        vy: &[f64],
    ) {
        assert!(
            (lx - self.lx).abs() <= 1e-12 * self.lx,
            "Gx: lx changed from {} to {}",
            self.lx,
            lx
        );
        assert!(ly.is_finite() && ly > 0.0, "Gx: ly must be positive");
        assert!(
            x.len() == y.len() && y.len() == vy.len(),
            "Gx: x, y and vy differ in length"
        );
        let n = x.len();
        let lx = self.lx;
        let inv_h = self.n_bins as f64 / (0.5 * lx);
        let n_bins = self.n_bins;
        let half_slab = 0.5 * self.slab;
        // The kernel's periodic convention: differences in [-L/2, L/2).
        let (inv_lx, inv_ly) = (1.0 / lx, 1.0 / ly);

        let blk = &mut self.current;
        for &v in vy {
            blk.self_sum += v * v;
        }
        blk.self_count += n as u64;

        // The differences by the kernel's branch-free form: about half of
        // the pairs need an image shift in x, unpredictably.
        let pair = |sum: &mut [f64], count: &mut [u64], a: usize, b: usize| {
            let (i, j) = if a < b { (a, b) } else { (b, a) };
            let dy = periodic_difference_f64(y[j] - y[i], ly, inv_ly);
            if dy.abs() < half_slab {
                let dx = periodic_difference_f64(x[j] - x[i] + gamma * dy, lx, inv_lx);
                let bin = ((dx.abs() * inv_h) as usize).min(n_bins - 1);
                sum[bin] += vy[i] * vy[j];
                count[bin] += 1;
            }
        };

        // More strips than particles only cost memory (a thin slab in a
        // tall box asked for 10^300 of them): at most n, each still at
        // least `slab` high.
        let n_strips = (ly / self.slab).floor().min(n as f64) as usize;
        if n_strips < 3 {
            for i in 0..n {
                for j in i + 1..n {
                    pair(&mut blk.pair_sum, &mut blk.pair_count, i, j);
                }
            }
        } else {
            // Counting sort of the particles by strip.
            let inv_hs = n_strips as f64 / ly;
            let strip: Vec<usize> = y
                .iter()
                .map(|&yi| ((wrap_into_box(yi, ly, inv_ly) * inv_hs) as usize).min(n_strips - 1))
                .collect();
            let mut start = vec![0usize; n_strips + 1];
            for &s in &strip {
                start[s + 1] += 1;
            }
            for s in 0..n_strips {
                start[s + 1] += start[s];
            }
            let mut fill = start.clone();
            let mut order = vec![0usize; n];
            for (i, &s) in strip.iter().enumerate() {
                order[fill[s]] = i;
                fill[s] += 1;
            }
            // One group of strips: each strip's pairs within it and with the
            // strip above.
            let group = |g: usize| {
                let (mut sum, mut count) = (vec![0.0; n_bins], vec![0u64; n_bins]);
                let last = ((g + 1) * GX_STRIPS_PER_JOB).min(n_strips);
                for s in g * GX_STRIPS_PER_JOB..last {
                    let here = &order[start[s]..start[s + 1]];
                    let up = (s + 1) % n_strips;
                    let above = &order[start[up]..start[up + 1]];
                    for (a, &i) in here.iter().enumerate() {
                        for &j in &here[a + 1..] {
                            pair(&mut sum, &mut count, i, j);
                        }
                        for &j in above {
                            pair(&mut sum, &mut count, i, j);
                        }
                    }
                }
                (sum, count)
            };
            let groups = n_strips.div_ceil(GX_STRIPS_PER_JOB);
            let sums: Vec<(Vec<f64>, Vec<u64>)> = match pool {
                Some(pool) if groups > 1 => {
                    use rayon::prelude::*;
                    pool.install(|| (0..groups).into_par_iter().map(group).collect())
                }
                _ => (0..groups).map(group).collect(),
            };
            for (sum, count) in &sums {
                for b in 0..n_bins {
                    blk.pair_sum[b] += sum[b];
                    blk.pair_count[b] += count[b];
                }
            }
        }

        self.current.samples += 1;
        if self.current.samples == self.block_len {
            let full = std::mem::replace(&mut self.current, GxBlock::new(self.n_bins));
            self.blocks.push(full);
            if self.blocks.len() == 2 * GX_MIN_BLOCKS {
                let old = std::mem::take(&mut self.blocks);
                for pair in old.chunks_exact(2) {
                    let mut b = pair[0].clone();
                    b.add(&pair[1]);
                    self.blocks.push(b);
                }
                self.block_len *= 2;
            }
        }
    }

    /// Sum of all samples' data.
    fn total(&self) -> GxBlock {
        let mut t = GxBlock::new(self.n_bins);
        for b in &self.blocks {
            t.add(b);
        }
        t.add(&self.current);
        t
    }

    /// The delete-one-block jackknife replicas over the complete blocks (empty
    /// with fewer than two).
    fn replicas(&self) -> Vec<GxBlock> {
        let k = self.blocks.len();
        if k < 2 {
            return Vec::new();
        }
        (0..k)
            .map(|skip| {
                let mut t = GxBlock::new(self.n_bins);
                for (i, b) in self.blocks.iter().enumerate() {
                    if i != skip {
                        t.add(b);
                    }
                }
                t
            })
            .collect()
    }

    /// The normalised correlation g(x)/g(0), one point per bin, with jackknife
    /// errors (see [`Gx`]). Empty before the first sample.
    pub fn result(&self) -> Vec<GxPoint> {
        if self.samples() == 0 {
            return Vec::new();
        }
        let total = self.total();
        let g = total.curve();
        let reps: Vec<Vec<Option<f64>>> = self.replicas().iter().map(GxBlock::curve).collect();
        let h = self.bin_width();
        (0..self.n_bins)
            .map(|b| {
                let err = match g[b] {
                    None => f64::NAN,
                    Some(_) => {
                        let vals: Option<Vec<f64>> = reps.iter().map(|r| r[b]).collect();
                        match vals {
                            Some(v) if v.len() >= 2 => jackknife_error(&v),
                            _ => f64::INFINITY,
                        }
                    }
                };
                GxPoint {
                    x: (b as f64 + 0.5) * h,
                    g: g[b].unwrap_or(f64::NAN),
                    err,
                    pairs: total.pair_count[b],
                }
            })
            .collect()
    }

    /// The correlation length xi and its error, `None` when g(x)/g(0) has no
    /// interior minimum (or no samples).
    ///
    /// The minimum is the lowest bin m among the bins with pairs; it is
    /// interior when bins m-1 and m+1 both exist and have pairs (a monotone
    /// curve has its lowest bin at an end). xi is refined from the bin centre
    /// by the vertex of the parabola through bins m-1, m, m+1, clamped to
    /// [x_{m-1}, x_{m+1}]. The error is a bootstrap over the complete
    /// sample blocks: [`XI_BOOTSTRAP`] resamples of the blocks with
    /// replacement (from a fixed seed, so the same data give the same bits),
    /// the same minimum position on each (a resample whose lowest bin is not
    /// interior contributes that bin's centre), and their standard
    /// deviation. It is infinite with fewer than two complete blocks.
    ///
    /// Not the jackknife of [`Gx::result`]'s bins: the position of a
    /// minimum is not a smooth function of the data, and a delete-one
    /// jackknife of it is not a consistent error (as for a median). Leaving
    /// out one block of 32 to 63 rarely moves the lowest bin of a broad,
    /// noisy minimum, so it gave error bars far below the scatter between
    /// runs (test `xi_error_is_the_scatter_between_runs`); the bootstrap
    /// moves it as often as new data would.
    pub fn xi(&self) -> Option<(f64, f64)> {
        if self.samples() == 0 {
            return None;
        }
        let h = self.bin_width();
        let (xi, interior) = min_position(&self.total().curve(), h)?;
        if !interior {
            return None;
        }
        let k = self.blocks.len();
        if k < 2 {
            return Some((xi, f64::INFINITY));
        }
        let mut rng = Pcg64::seed_from_u64(XI_BOOTSTRAP_SEED);
        let mut positions = Vec::with_capacity(XI_BOOTSTRAP);
        for _ in 0..XI_BOOTSTRAP {
            let mut t = GxBlock::new(self.n_bins);
            for _ in 0..k {
                // A uniform index in 0..k (multiply-shift; its bias, below
                // k / 2^64, is nothing here).
                let i = ((u128::from(rng.next_u64()) * k as u128) >> 64) as usize;
                t.add(&self.blocks[i]);
            }
            match min_position(&t.curve(), h) {
                Some((p, _)) => positions.push(p),
                None => return Some((xi, f64::INFINITY)),
            }
        }
        Some((xi, std_dev(&positions)))
    }
}

/// Resamples of the bootstrap error of [`Gx::xi`]: its relative
/// uncertainty is `1 / sqrt(2 * 200)`, 5%.
pub const XI_BOOTSTRAP: usize = 200;

/// The fixed seed of [`Gx::xi`]'s bootstrap.
const XI_BOOTSTRAP_SEED: u64 = 0x5845_4a41_4d5f_7869;

/// Sample standard deviation (`n - 1`); 0 for fewer than two values.
fn std_dev(v: &[f64]) -> f64 {
    if v.len() < 2 {
        return 0.0;
    }
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
}

/// Delete-one jackknife standard error from the replica estimates:
/// `sqrt((K - 1) / K * sum (v_k - mean)^2)`.
fn jackknife_error(v: &[f64]) -> f64 {
    let k = v.len() as f64;
    let mean = v.iter().sum::<f64>() / k;
    let ss: f64 = v.iter().map(|x| (x - mean).powi(2)).sum();
    ((k - 1.0) / k * ss).sqrt()
}

/// Position of the lowest valid bin of a curve, refined by a parabola when it
/// is interior, and whether it is interior; `None` when no bin is valid.
fn min_position(g: &[Option<f64>], h: f64) -> Option<(f64, bool)> {
    let mut best: Option<(usize, f64)> = None;
    for (b, v) in g.iter().enumerate().filter_map(|(b, v)| v.map(|v| (b, v))) {
        if best.is_none_or(|(_, bv)| v < bv) {
            best = Some((b, v));
        }
    }
    let (m, gm) = best?;
    let centre = (m as f64 + 0.5) * h;
    let neighbours = (m > 0 && m + 1 < g.len())
        .then(|| g[m - 1].zip(g[m + 1]))
        .flatten();
    match neighbours {
        None => Some((centre, false)),
        Some((gl, gr)) => {
            let curv = gl - 2.0 * gm + gr;
            let delta = if curv > 0.0 {
                (0.5 * h * (gl - gr) / curv).clamp(-h, h)
            } else {
                0.0
            };
            Some((centre + delta, true))
        }
    }
}

#[cfg(test)]
mod tests;
