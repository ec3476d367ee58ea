//! The snapshot: one configuration of the sheared packing, as every file
//! format sees it.
//!
//! This module owns [`Snapshot`], the interchange struct that the GSD
//! (`gsd/`) and extended-XYZ (`xyz.rs`) modules write and read and that a
//! run converts its state to and from, with what the formats share: the
//! checks every writer relies on ([`validate_snapshot`]), the type names and
//! type ids of small and big particles, and the wrap of a coordinate into
//! the box.

/// Interchange representation of one configuration of the sheared packing.
///
/// Coordinates are reduced: `x ∈ [0, lx)`, `y ∈ [0, ly)`, lab position
/// `(x + gamma * y, y)`.
#[derive(Clone, Debug, PartialEq)]
pub struct Snapshot {
    /// Box length along the flow direction.
    pub lx: f64,
    /// Box length along the gradient direction.
    pub ly: f64,
    /// Working strain: the box tilt (Lees-Edwards offset divided by `ly`).
    pub gamma: f64,
    /// Total accumulated strain (not reduced by box remaps).
    pub strain: f64,
    /// Simulation time.
    pub time: f64,
    /// Integration step counter.
    pub step: u64,
    /// Reduced x coordinates.
    pub x: Vec<f64>,
    /// Reduced y coordinates.
    pub y: Vec<f64>,
    /// Particle radii.
    pub radius: Vec<f64>,
    /// Extra per-frame scalars (GSD `log/<name>` chunks, extended-XYZ comment keys).
    pub log: Vec<(String, f64)>,
}

/// Particle type names shared by all formats: `A` = small, `B` = big.
pub const TYPE_NAMES: [&str; 2] = ["A", "B"];

/// Type id of each particle: 0 (`A`, small) when its radius is below the mean of
/// the smallest and largest radius, else 1 (`B`, big). A monodisperse system is all `A`.
pub fn type_ids(radius: &[f64]) -> Vec<u32> {
    let min = radius.iter().copied().fold(f64::INFINITY, f64::min);
    let max = radius.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if min >= max {
        return vec![0; radius.len()];
    }
    let mid = 0.5 * (min + max);
    radius.iter().map(|&r| u32::from(r >= mid)).collect()
}

/// Checks the invariants every writer relies on: equal lengths, a finite positive
/// box, finite coordinates, strains and time, finite positive radii, and log names
/// that are non-empty and unique. Returns a description of the first violation.
pub fn validate_snapshot(s: &Snapshot) -> std::result::Result<(), String> {
    let n = s.x.len();
    if s.y.len() != n || s.radius.len() != n {
        return Err(format!(
            "length mismatch: x has {}, y has {}, radius has {}",
            n,
            s.y.len(),
            s.radius.len()
        ));
    }
    if !(s.lx.is_finite() && s.lx > 0.0 && s.ly.is_finite() && s.ly > 0.0) {
        return Err(format!(
            "box must be finite and positive, got {} x {}",
            s.lx, s.ly
        ));
    }
    for (what, v) in [("gamma", s.gamma), ("strain", s.strain), ("time", s.time)] {
        if !v.is_finite() {
            return Err(format!("{what} is not finite ({v})"));
        }
    }
    for i in 0..n {
        if !(s.x[i].is_finite() && s.y[i].is_finite()) {
            return Err(format!("particle {i}: coordinates are not finite"));
        }
        if !(s.radius[i].is_finite() && s.radius[i] > 0.0) {
            return Err(format!(
                "particle {i}: radius {} is not positive",
                s.radius[i]
            ));
        }
    }
    for (k, (name, _)) in s.log.iter().enumerate() {
        if name.is_empty() || name.contains('\0') {
            return Err(format!(
                "log entry {k}: name {name:?} is empty or contains NUL"
            ));
        }
        if s.log[..k].iter().any(|(other, _)| other == name) {
            return Err(format!("log entry {k}: duplicate name {name:?}"));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monodisperse_is_all_type_a() {
        assert_eq!(type_ids(&[0.5, 0.5]), vec![0, 0]);
        assert_eq!(type_ids(&[0.5, 0.7, 0.6]), vec![0, 1, 1]);
        assert_eq!(type_ids(&[]), Vec::<u32>::new());
    }

    /// The formats wrap with the kernel's one convention, `[0, l)`: never
    /// `l`, never `-0` (a file would show `-0e0`).
    #[test]
    fn the_kernel_s_wrap_is_half_open() {
        use shearjam_kernel::wrap_periodic;
        assert_eq!(wrap_periodic(-1e-300, 2.0f64).to_bits(), 0.0f64.to_bits());
        assert_eq!(wrap_periodic(-0.0, 2.0f64).to_bits(), 0.0f64.to_bits());
        assert_eq!(wrap_periodic(2.0, 2.0), 0.0);
        assert_eq!(wrap_periodic(-0.5, 2.0), 1.5);
        assert_eq!(wrap_periodic(4.25, 2.0), 0.25);
        assert!(wrap_periodic(-1e-17, 1.0) < 1.0);
        assert!(wrap_periodic(1.0 - f64::EPSILON / 2.0, 1.0) < 1.0);
    }
}
