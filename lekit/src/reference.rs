//! The kit's own reference geometry: the Lees-Edwards minimum image from lab
//! positions, and the brute-force contact list, written as plainly as
//! possible (no cells, no reduced coordinates), so that a simulator is
//! compared with the definition rather than with another optimisation.

/// The minimum-image lab separation `r_i - r_j` in an `lx` x `ly` box at
/// working strain `gamma`: the image one period up is shifted by
/// `gamma ly` along x.
///
/// For pairs closer than `min(lx, ly) / 2` this is the unique shortest
/// image whatever the strain: every other image is at least `min(lx, ly)`
/// away.
pub fn separation(lx: f64, ly: f64, gamma: f64, pi: [f64; 2], pj: [f64; 2]) -> [f64; 2] {
    let mut dy = pi[1] - pj[1];
    let n = (dy / ly).round();
    dy -= n * ly;
    let mut dx = pi[0] - pj[0] - n * gamma * ly;
    dx -= (dx / lx).round() * lx;
    [dx, dy]
}

/// Every pair `(i, j)`, `i < j`, closer than `radius[i] + radius[j]`, with
/// its separation, by checking all `N (N - 1) / 2` pairs.
pub fn contacts(
    lx: f64,
    ly: f64,
    gamma: f64,
    pos: &[[f64; 2]],
    radius: &[f64],
) -> Vec<((usize, usize), [f64; 2])> {
    let mut out = Vec::new();
    for i in 0..pos.len() {
        for j in i + 1..pos.len() {
            let r = separation(lx, ly, gamma, pos[i], pos[j]);
            let d = radius[i] + radius[j];
            if r[0] * r[0] + r[1] * r[1] < d * d {
                out.push(((i, j), r));
            }
        }
    }
    out
}

/// Pairs that cross the top/bottom boundary (their minimum image goes
/// through the sheared boundary, where the image shift matters).
pub fn crosses_boundary(ly: f64, pi: [f64; 2], pj: [f64; 2]) -> bool {
    ((pi[1] - pj[1]) / ly).round() != 0.0
}
