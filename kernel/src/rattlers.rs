//! Rattlers: the particles of a packing that carry no load.
//!
//! A particle with fewer than `d + 1 = 3` contacts (in 2D) cannot be in
//! stable force balance under repulsive central forces; it is a rattler.
//! Taking its contacts away can leave a neighbour with fewer than three, so
//! the test is repeated on the remaining particles until nothing changes
//! (O'Hern et al., PRE 68, 011306 (2003)). The contact number of the
//! backbone, `z = 2 N_c / (N - N_r)`, is what reaches the isostatic value
//! `2d = 4` at jamming.

use crate::error::CapacityError;
use crate::neighbours::Neighbours;
use crate::scalar::Scalar;
use crate::state::System;

/// Contacts a particle needs to be part of the backbone: `d + 1` in `d = 2`.
pub const MIN_CONTACTS: u32 = 3;

/// The rattlers and the backbone's contacts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Rattlers {
    /// Particles with fewer than [`MIN_CONTACTS`] contacts, found
    /// recursively.
    pub rattlers: usize,
    /// All overlapping pairs.
    pub contacts: u32,
    /// Overlapping pairs between two non-rattlers.
    pub backbone_contacts: u32,
    /// Passes over the pairs (1 + the rounds of removal).
    pub passes: u32,
}

impl Rattlers {
    /// The contact number `2 N_c / N` of all `n` particles.
    pub fn z(&self, n: usize) -> f64 {
        2.0 * f64::from(self.contacts) / n as f64
    }
    /// The backbone's contact number `2 N_c' / (N - N_r)`; zero when every
    /// particle is a rattler.
    pub fn z_backbone(&self, n: usize) -> f64 {
        let left = n.saturating_sub(self.rattlers);
        if left == 0 {
            0.0
        } else {
            2.0 * f64::from(self.backbone_contacts) / left as f64
        }
    }
}

impl<S: Scalar, B: AsRef<[S]> + AsMut<[S]>> System<S, B> {
    /// Finds the rattlers of the current state: `rattler[i]` is set for
    /// each, `contacts[i]` holds particle `i`'s contacts with non-rattlers
    /// (both caller-owned, at least `N` long). A contact is a pair closer
    /// than the sum of its radii.
    ///
    /// # Errors
    /// A capacity error from the neighbour structure, or
    /// [`CapacityError::TooManyParticles`] when a slice is shorter than `N`.
    pub fn rattlers<N: Neighbours<S>>(
        &self,
        nb: &mut N,
        contacts: &mut [u32],
        rattler: &mut [bool],
    ) -> Result<Rattlers, CapacityError> {
        let n = self.n;
        let short = contacts.len().min(rattler.len());
        if short < n {
            return Err(CapacityError::TooManyParticles { n, capacity: short });
        }
        let (contacts, rattler) = (&mut contacts[..n], &mut rattler[..n]);
        let (x, y, radius) = (self.x.as_ref(), self.y.as_ref(), self.radius.as_ref());
        nb.rebuild(&self.geom, x, y, radius, self.cutoff)?;
        rattler.fill(false);
        let gamma = self.geom.gamma();
        let mut all = 0u32;
        let mut passes = 0u32;
        loop {
            passes += 1;
            contacts.fill(0);
            let mut pairs = 0u32;
            let mut backbone = 0u32;
            nb.for_each_pair(&self.geom, gamma, x, y, self.cutoff, |i, j, _, _, r2| {
                let d = radius[i] + radius[j];
                if r2 >= d * d {
                    return;
                }
                pairs += 1;
                if !rattler[i] && !rattler[j] {
                    backbone += 1;
                    contacts[i] += 1;
                    contacts[j] += 1;
                }
            });
            if passes == 1 {
                all = pairs;
            }
            let mut removed = false;
            for (c, r) in contacts.iter().zip(rattler.iter_mut()) {
                if !*r && *c < MIN_CONTACTS {
                    *r = true;
                    removed = true;
                }
            }
            if !removed {
                return Ok(Rattlers {
                    rattlers: rattler.iter().filter(|&&r| r).count(),
                    contacts: all,
                    backbone_contacts: backbone,
                    passes,
                });
            }
        }
    }
}
