//! What a run may ask of the machine: the memory it needs, estimated from
//! the particle count, the box and the g(x) bins before anything is
//! allocated, against what the machine has free.
//!
//! Why: a tiny density or a huge box in an init file makes the cell list
//! of the neighbour structure grow with the box area, not with N; a tiny
//! `gx_bin` makes g(x) grow with Lx. Allocating such a run aborted the
//! process (a multi-terabyte allocation) or panicked (`capacity overflow`).
//! Now it is refused with the figure before the output folder exists.

use super::RunError;
use crate::neighbours::{layout_for, Layout, PAIRS_PER_PARTICLE, SKIN, SLOTS_PER_PARTICLE};
use shearjam_kernel::{Rows, VerletList, WORK_PER_PARTICLE};

/// Bytes of the parts of a run that grow with its inputs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Footprint {
    /// Coordinates, radii and the kernel's work arrays.
    pub particles: u128,
    /// The neighbour structure: its cell list (box area / cell area) and pairs.
    pub neighbours: u128,
    /// The g(x) accumulator (up to 65 blocks of its bins).
    pub gx: u128,
}

impl Footprint {
    /// The estimate of a run of `n` particles of a `scalar_bytes`-byte
    /// scalar type in an `lx` x `ly` box with interaction range `cutoff`
    /// and `gx_bins` g(x) bins. Saturates instead of overflowing.
    pub fn of(
        n: usize,
        lx: f64,
        ly: f64,
        cutoff: f64,
        gx_bins: usize,
        scalar_bytes: usize,
    ) -> Self {
        let n128 = n as u128;
        let s = scalar_bytes as u128;
        // The run state (f64 x, y, radius) twice (a snapshot for output),
        // the kernel's x, y, radius and work arrays.
        let particles = n128 * (6 * 8) + n128 * s * (3 + WORK_PER_PARTICLE as u128);
        type L = VerletList<f64, Vec<f64>, Vec<u32>>;
        let reals = L::reals_needed(n, PAIRS_PER_PARTICLE) as u128;
        let ints = L::ints_needed(n, lx, ly, cutoff, SKIN, PAIRS_PER_PARTICLE) as u128;
        // The rows of the two-pass loop, from N = ROWS_FROM.
        let (row_reals, row_ints) = if layout_for(n) == Layout::Rows {
            type R = Rows<f64, Vec<f64>, Vec<u32>>;
            (
                R::reals_needed(n, PAIRS_PER_PARTICLE) as u128,
                R::ints_needed(n, SLOTS_PER_PARTICLE) as u128,
            )
        } else {
            (0, 0)
        };
        // The list grows by half when it first overflows.
        let neighbours = ((reals + row_reals) * s + (ints + row_ints) * 4) * 3 / 2;
        // 64 complete blocks and the one being filled, 16 bytes a bin; the
        // checkpoint encodes them once more.
        let gx = 2 * 65 * 16 * gx_bins as u128;
        Self {
            particles,
            neighbours,
            gx,
        }
    }

    /// The whole estimate. A checkpoint encodes the state once more
    /// (particles and g(x)), so those count twice.
    pub fn total(&self) -> u128 {
        2 * self.particles + self.neighbours + self.gx
    }
}

/// Bytes the system says are available (`MemAvailable` in
/// `/proc/meminfo`); `None` where that cannot be read (not Linux).
pub(super) fn available_bytes() -> Option<u128> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    parse_meminfo(&text)
}

fn parse_meminfo(text: &str) -> Option<u128> {
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let mut words = line.split_whitespace().skip(1);
    let kb: u128 = words.next()?.parse().ok()?;
    match words.next() {
        Some("kB") | None => Some(kb * 1024),
        Some(_) => None,
    }
}

/// `12.3 GiB`, `456 MiB`.
pub(super) fn human(bytes: u128) -> String {
    const GIB: f64 = (1u64 << 30) as f64;
    let b = bytes as f64;
    if b >= 1024.0 * 1024.0 * GIB {
        format!("{:.3e} GiB", b / GIB)
    } else if b >= GIB {
        format!("{:.1} GiB", b / GIB)
    } else {
        format!("{:.0} MiB", (b / (1u64 << 20) as f64).ceil())
    }
}

/// Refuses a run whose [`Footprint`] exceeds the memory available (or, where
/// that is unknown, what a process can address), naming the figures; `what`
/// names the run (`n = 256, box 1e6 x 1e6`).
pub(super) fn check(fp: &Footprint, what: &str) -> Result<(), RunError> {
    check_against(fp, what, available_bytes())
}

fn check_against(fp: &Footprint, what: &str, available: Option<u128>) -> Result<(), RunError> {
    let need = fp.total();
    let limit = available
        .unwrap_or(isize::MAX as u128)
        .min(isize::MAX as u128);
    if need <= limit {
        return Ok(());
    }
    let largest = if fp.neighbours >= fp.gx.max(fp.particles) {
        "the neighbour cell list, which grows with the box area: raise rho or use a smaller box"
    } else if fp.gx >= fp.particles {
        "g(x), whose bins grow with Lx / gx_bin: raise gx_bin"
    } else {
        "the particles: lower n"
    };
    let have = match available {
        Some(a) => format!("the machine has {} available (MemAvailable)", human(a)),
        None => "more than a process can address".to_owned(),
    };
    Err(RunError::Input(format!(
        "{what}: the run needs about {} of memory ({} particles, {} neighbour list, {} g(x)) but {have}; the largest part is {largest}",
        human(need),
        human(fp.particles),
        human(fp.neighbours),
        human(fp.gx)
    )))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn meminfo_is_read_in_bytes() {
        let text = "MemTotal:       16384 kB\nMemFree:  100 kB\nMemAvailable:    2048 kB\n";
        assert_eq!(parse_meminfo(text), Some(2048 * 1024));
        assert_eq!(parse_meminfo("MemTotal: 1 kB\n"), None);
    }

    #[test]
    fn the_default_run_is_small_and_a_dilute_one_is_refused_with_the_figure() {
        let small = Footprint::of(256, 17.8, 17.8, 1.4, 36, 8);
        assert!(small.total() < 10 << 20, "{small:?}");
        assert!(check_against(&small, "x", Some(1 << 30)).is_ok());
        // rho = 1e-9 at n = 256: a box of 5e5 on a side, 10^11 cells.
        let dilute = Footprint::of(256, 5.4e5, 5.4e5, 1.4, 36, 8);
        let e = check_against(&dilute, "n = 256", Some(8 << 30)).unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains("8.0 GiB available"), "{msg}");
        assert!(msg.contains("cell list"), "{msg}");
        assert!(!msg.contains('\n'));
        // Saturated cell counts do not overflow the estimate.
        let huge = Footprint::of(256, 1e70, 1e70, 1.4, 36, 8);
        assert!(check_against(&huge, "x", None).is_err());
    }

    #[test]
    fn the_rows_count_from_the_size_that_uses_them() {
        use crate::neighbours::ROWS_FROM;
        // The same density at N = ROWS_FROM - 1 and ROWS_FROM: the rows'
        // storage (a slot index per padded partner, two pair forces per
        // pair) appears at the jump, about 60 bytes per particle in f64.
        let per = |n: usize| {
            let l = (n as f64 * 1.162 / 0.84).sqrt();
            Footprint::of(n, l, l, 1.4, 36, 8).neighbours as f64 / n as f64
        };
        let (below, at) = (per(ROWS_FROM - 1), per(ROWS_FROM));
        assert!(at - below > 60.0, "{below} -> {at} bytes per particle");
    }
}
