//! What a run can finish: requests that can never end are refused before
//! the folder is made.
//!
//! Why: a strain target over a strain rate of 1e-300, a `dt` of 1e-12, a
//! start file at strain 1e300 (where a step's strain is lost in the f64
//! rounding of the total) or a `jam_tol` below the rounding of the speeds
//! (a balanced state never passes the jamming test) were accepted and ran
//! forever without a word. Here the steps a request needs are bounded from
//! below, and a request over [`MAX_STEPS`] is refused with the figure
//! (`--allow-long` runs it anyway); a start strain too large to count on
//! is refused with the accepted range.

use super::{RunError, RunOptions};
use crate::config::{num, EnsembleKind, RunConfig, ScalarKind};
use anyhow::Result;

/// The most steps a run may need (at least) without `--allow-long`: at a
/// microsecond a step, over eleven days.
pub const MAX_STEPS: f64 = 1e12;

/// The f64 spacing around a start strain may be at most this fraction of
/// the strain the run counts to (its target, else its transient).
const STRAIN_RESOLUTION: f64 = 1e-6;

/// `jam_tol` must be at least this many machine epsilons of the scalar
/// type: a balanced state's speeds, relative to `sigma`, do not fall below
/// the rounding of its forces.
const JAM_TOL_EPS: f64 = 4.0;

/// Refuses a start file whose total strain `strain` is so large that f64
/// cannot count this run's strain on it. `init` names the file.
pub(super) fn check_start_strain(cfg: &RunConfig, init: &str, strain: f64) -> Result<()> {
    let Some(count_to) = cfg
        .total_strain_target()
        .or(Some(cfg.transient).filter(|t| *t > 0.0))
    else {
        return Ok(());
    };
    let spacing = ulp(strain.abs());
    if strain.is_finite() && spacing <= STRAIN_RESOLUTION * count_to {
        return Ok(());
    }
    // ulp(x) <= x * 2^-52: the largest start strain that still counts.
    let largest = STRAIN_RESOLUTION * count_to * (1u64 << 52) as f64;
    Err(RunError::Input(format!(
        "init = \"{init}\": its strain {} is too large to count this run's strain {} on: f64 values there are {} apart (the strain would not advance); accepted |strain| up to about {:.1e}: reset the strain of the start file",
        num(strain),
        num(count_to),
        sci(spacing),
        largest
    ))
    .into())
}

/// Two disks of a start file closer than this fraction of their contact
/// distance are refused: at `r = 0` their force has no direction (it is
/// zero, so nothing separates them), and near it the tangential stiffness
/// `d / r` drives the stable time step towards zero (a pair on one spot
/// took it to 5e-8). Physical packings stay far from it: at this bound a
/// pair overlaps by 99.9 % of its contact distance.
pub const COINCIDENT: f64 = 1e-3;

/// Refuses a start file (`init` names it) with two disks closer than
/// [`COINCIDENT`] of their contact distance, naming the first such pair.
/// A sweep over the disks sorted by `y` compares each with those less
/// than the largest such distance above it (the periodic box's top band
/// with the bottom's), by the Lees-Edwards minimum image: O(N log N).
///
/// First the box's tilt: a working strain `gamma` outside the window
/// `[-Lx/(2 Ly), Lx/(2 Ly)]` that shearjam and LAMMPS keep it in (a
/// Lattice tilt of 1e6 in a 6 x 6 box) was accepted, the folder made, and
/// the first step failed ("moves by 4.2e3 in one step"), exit 1 and a
/// half-written folder.
pub(super) fn check_start_pairs(init: &str, s: &crate::io::gsd::Snapshot) -> Result<()> {
    let window = s.lx / (2.0 * s.ly);
    if s.gamma.is_finite() && window.is_finite() && s.gamma.abs() > window * (1.0 + 1e-9) {
        return Err(RunError::Input(format!(
            "init = \"{init}\": its box tilt is gamma = {} (tilt / Ly), outside the window accepted, |gamma| <= Lx/(2 Ly) = {}: remap it by a multiple of Lx/Ly (the tilt by a multiple of Lx), or start it at gamma = 0",
            sci(s.gamma),
            sci(window)
        ))
        .into());
    }
    let n = s.x.len();
    let Ok(geom) = shearjam_kernel::LeesEdwards::new(s.lx, s.ly, s.gamma) else {
        return Ok(()); // the box is refused elsewhere, with its own message
    };
    let reach = COINCIDENT * 2.0 * s.radius.iter().fold(0.0f64, |m, &r| m.max(r));
    let y: Vec<f64> = s.y.iter().map(|&v| geom.wrap_y(v)).collect();
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| y[a].total_cmp(&y[b]));
    for (k, &i) in order.iter().enumerate() {
        for step in 1..n {
            let j = order[(k + step) % n];
            if (y[j] - y[i]).rem_euclid(s.ly) >= reach {
                break;
            }
            let (dx, dy) = geom.separation(s.x[i], s.y[i], s.x[j], s.y[j]);
            let r = dx.hypot(dy);
            let contact = s.radius[i] + s.radius[j];
            if r < COINCIDENT * contact {
                let (a, b) = (i.min(j), i.max(j));
                return Err(RunError::Input(format!(
                    "init = \"{init}\": particles {a} and {b} are {} apart, closer than {} of their contact distance {} (their force has no direction there and the time step would collapse): move one of them",
                    sci(r),
                    num(COINCIDENT),
                    num(contact)
                ))
                .into());
            }
        }
    }
    Ok(())
}

/// `x` in its shortest exact form, or as `1e-12` where that is long.
fn sci(x: f64) -> String {
    let plain = num(x);
    if plain.len() > 9 {
        format!("{x:.3e}").replace(".000e", "e")
    } else {
        plain
    }
}

/// The distance from `x` (finite, >= 0) to the next larger f64.
fn ulp(x: f64) -> f64 {
    if !x.is_finite() {
        return f64::INFINITY;
    }
    f64::from_bits(x.to_bits() + 1) - x
}

/// The time step a run takes: automatic, or the user's.
pub(super) enum Step {
    /// Chosen by the run, at most this cap.
    Auto(f64),
    /// The user's `dt`.
    Fixed(f64),
}

/// Refuses a run that needs more than [`MAX_STEPS`] steps at least, or whose
/// jamming test can never pass, unless `--allow-long`. Called once the time
/// step is chosen; `area` is the box's `Lx Ly`.
pub(super) fn check_steps(cfg: &RunConfig, step: Step, area: f64, opts: &RunOptions) -> Result<()> {
    if opts.allow_long {
        return Ok(());
    }
    let scalar_name = match cfg.scalar {
        ScalarKind::F64 => "f64",
        ScalarKind::F32 => "f32",
    };
    let stress = cfg.ensemble == EnsembleKind::Stress;
    if stress {
        let eps = match cfg.scalar {
            ScalarKind::F64 => f64::EPSILON,
            ScalarKind::F32 => f32::EPSILON as f64,
        };
        let least = JAM_TOL_EPS * eps;
        if cfg.jam_tol < least {
            return Err(RunError::Input(format!(
                "jam_tol = {} is below what {} resolves: a balanced state's speeds do not fall below the rounding of its forces, so a jammed run would never stop; accepted for scalar = \"{}\" [{least:.1e}, 1e-2] (or pass --allow-long)",
                sci(cfg.jam_tol),
                scalar_name,
                scalar_name
            ))
            .into());
        }
    }
    let (dt, dt_words) = match step {
        Step::Auto(cap) => (cap, format!("dt <= {} (automatic)", sci(cap))),
        Step::Fixed(dt) => (dt, format!("dt = {}", sci(dt))),
    };
    // The mean strain rate of steady flow is at most D_gamma A sigma under
    // stress control (the power balance: <gamma-dot^2>/D_gamma <= A sigma
    // <gamma-dot>); the start's relaxation adds a strain of the order of its
    // overlaps over the box, far below a strain target.
    let (rate, rate_words) = if stress {
        let r = cfg.d_gamma * area * cfg.sigma;
        (
            r,
            format!(
                "a strain rate of at most {} (the free-flow rate D_gamma A sigma)",
                sci(r)
            ),
        )
    } else {
        (cfg.rate, format!("the strain rate {}", sci(cfg.rate)))
    };
    let by_strain = cfg.total_strain_target().map(|s| {
        (
            s / (rate * dt),
            format!("strain {} at {rate_words} with {dt_words}", sci(s)),
        )
    });
    let by_time = cfg
        .time
        .map(|t| (t / dt, format!("time {} with {dt_words}", sci(t))));
    let need = match (by_strain, by_time) {
        (Some(a), Some(b)) => {
            if a.0 <= b.0 {
                a
            } else {
                b
            }
        }
        (Some(a), None) | (None, Some(a)) => a,
        (None, None) => return Ok(()),
    };
    if need.0.is_nan() || need.0 <= MAX_STEPS {
        return Ok(());
    }
    Err(RunError::Input(format!(
        "the run needs at least about {:.1e} steps ({}), more than the {MAX_STEPS:.0e} a run may take: it would not finish; raise dt, sigma or rate, or lower strain or time (or pass --allow-long to run it anyway)",
        need.0, need.1
    ))
    .into())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ulp_is_the_spacing() {
        assert_eq!(ulp(1.0), f64::EPSILON);
        assert!(ulp(1e300) > 1e280);
        assert_eq!(ulp(f64::INFINITY), f64::INFINITY);
    }

    #[test]
    fn a_start_strain_of_1e300_is_refused_and_a_modest_one_is_not() {
        let cfg = RunConfig::default();
        assert!(check_start_strain(&cfg, "a.xyz", 123.5).is_ok());
        let e = check_start_strain(&cfg, "a.xyz", 1e300)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("strain 1e300") && e.contains("accepted |strain| up to about 4.5e10"),
            "{e}"
        );
        assert!(!e.contains('\n'));
    }
}
