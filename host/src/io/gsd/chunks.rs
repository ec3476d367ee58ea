//! Chunk encoding: a snapshot's fields as the schema's chunks, the frame
//! centring, and the extra per-frame arrays.

use super::*;

/// A chunk ready to be written.
pub(super) struct Chunk {
    pub(super) name: String,
    pub(super) ty: u8,
    pub(super) n: u64,
    pub(super) m: u32,
    pub(super) data: Vec<u8>,
}

pub(super) fn f32_bytes(v: impl IntoIterator<Item = f32>) -> Vec<u8> {
    v.into_iter().flat_map(f32::to_le_bytes).collect()
}

pub(super) fn scalar_f64(name: &str, v: f64) -> Chunk {
    Chunk {
        name: name.to_string(),
        ty: ty::F64,
        n: 1,
        m: 1,
        data: v.to_le_bytes().to_vec(),
    }
}

/// `particles/types` as NT x M i8 rows, each NUL-padded.
pub(super) fn types_chunk() -> Chunk {
    let m = TYPE_NAMES.iter().map(|t| t.len()).max().unwrap_or(0) + 1;
    let mut data = Vec::new();
    for t in TYPE_NAMES {
        let mut row = t.as_bytes().to_vec();
        row.resize(m, 0);
        data.extend(row);
    }
    Chunk {
        name: "particles/types".into(),
        ty: ty::I8,
        n: TYPE_NAMES.len() as u64,
        m: m as u32,
        data,
    }
}

/// Frame-0 values of the chunks written only when they change.
#[derive(Clone, Debug, Default)]
pub(super) struct StaticChunks {
    pub(super) n: u32,
    pub(super) types: Option<Vec<u8>>,
    pub(super) typeid: Option<Vec<u8>>,
    pub(super) diameter: Option<Vec<u8>>,
    /// Sorted `log/…` chunk names of frame 0; every later frame must have the same set.
    pub(super) log_names: Vec<String>,
}

/// The remaps of a snapshot, `(strain - gamma) Ly/Lx` rounded (0 when that is
/// not finite), as the half-box shift of the file's frame and the whole boxes:
/// `(remaps mod 2 == 1, floor(remaps / 2))`.
///
/// The file's frame is centred on the box centre moving with the *total*
/// strain, `(Lx/2 + strain Ly/2, Ly/2)` in the lab frame of the reduced
/// coordinates: a remap changes the working strain by `Lx/Ly`, which would
/// move a centre taken at the working strain by `Lx/2`, half a box, and no
/// image count could undo that jump. With the total strain the frame is
/// continuous in time, so positions unwrapped with `particles/image` are.
pub(super) fn frame_shift(s: &Snapshot) -> (bool, i64) {
    let r = ((s.strain - s.gamma) * s.ly / s.lx).round();
    let r = if r.is_finite() && r.abs() < 9e15 {
        r as i64
    } else {
        0
    };
    (r.rem_euclid(2) == 1, r.div_euclid(2))
}

/// The reduced x of the file's frame, in `[0, Lx)`: `x - Lx/2` when the remap
/// count is odd (see [`frame_shift`]), with the boxes that wrap removed
/// (1 or 0).
pub(super) fn frame_x(lx: f64, x: f64, half: bool) -> (f64, i32) {
    let x = wrap_periodic(x, lx);
    if !half {
        return (x, 0);
    }
    let xs = x - 0.5 * lx;
    if xs < 0.0 {
        (wrap_periodic(xs + lx, lx), 1)
    } else {
        (xs, 0)
    }
}

/// The centred lab position of a reduced coordinate pair in the file's frame
/// (see [`frame_shift`]), kept inside the half-open box in y (f32 rounding could
/// otherwise land on `+Ly/2`).
pub(super) fn centred_position(s: &Snapshot, x: f64, y: f64, half: bool) -> [f64; 3] {
    let (x, _) = frame_x(s.lx, x, half);
    let y = wrap_periodic(y, s.ly);
    let yc = y - 0.5 * s.ly;
    let xc = (x - 0.5 * s.lx) + s.gamma * yc;
    [xc, yc, 0.0]
}

/// [`centred_position`] as f32, y kept below `+Ly/2`.
pub(super) fn centred_position_f32(s: &Snapshot, x: f64, y: f64, half: bool) -> [f32; 3] {
    let [xc, yc, _] = centred_position(s, x, y, half);
    let half_ly = (0.5 * s.ly) as f32;
    let mut yf = yc as f32;
    if yf >= half_ly {
        // Largest f32 below `half_ly` (positive, so decrementing the bits is exact).
        yf = f32::from_bits(half_ly.to_bits().saturating_sub(1));
    }
    [xc as f32, yf, 0.0]
}

/// Per-particle data a frame may carry beyond the [`Snapshot`].
#[derive(Clone, Copy, Debug, Default)]
pub struct FrameExtras<'a> {
    /// `particles/velocity`: each particle's velocity `(v_x, v_y)` in the lab
    /// frame's axes (written as given; a run writes the non-affine velocity).
    pub velocity: Option<&'a [[f64; 2]]>,
    /// Image counts of the snapshot's reduced coordinates: the unwrapped
    /// reduced coordinates are `x + image[i][0] Lx`, `y + image[i][1] Ly`, and
    /// the unwrapped lab position `(x_u + gamma y_u, y_u)` is continuous in
    /// time. Written as `particles/image`, converted to the file's frame so
    /// that `position + image_x a1 + image_y a2` (`a1 = (Lx, 0)`,
    /// `a2 = (gamma Ly, Ly)`) is that unwrapped position less the centre.
    pub image: Option<&'a [[i32; 2]]>,
}

/// Arrays of one frame as the file holds them (see [`GsdReader::read_arrays`]).
#[derive(Clone, Debug, PartialEq)]
pub struct FrameArrays {
    /// `configuration/box`: `[Lx, Ly, Lz, xy, xz, yz]`.
    pub box_: [f64; 6],
    /// `particles/position`, `N` rows.
    pub position: Vec<[f64; 3]>,
    /// `particles/velocity`, if present.
    pub velocity: Option<Vec<[f64; 3]>>,
    /// `particles/image`, if present.
    pub image: Option<Vec<[i64; 3]>>,
    /// `log/shear/strain_total`, if present.
    pub strain_total: Option<f64>,
    /// `log/time`, if present.
    pub time: Option<f64>,
    /// `configuration/step` (0 if absent).
    pub step: u64,
}

impl FrameArrays {
    /// The unwrapped positions `position + image_x a1 + image_y a2` with
    /// `a1 = (Lx, 0)`, `a2 = (xy Ly, Ly)` of this frame's box (`None` without
    /// `particles/image`).
    pub fn unwrapped(&self) -> Option<Vec<[f64; 2]>> {
        let img = self.image.as_ref()?;
        let (lx, ly, xy) = (self.box_[0], self.box_[1], self.box_[3]);
        Some(
            self.position
                .iter()
                .zip(img)
                .map(|(p, i)| {
                    let (ix, iy) = (i[0] as f64, i[1] as f64);
                    [p[0] + ix * lx + iy * xy * ly, p[1] + iy * ly]
                })
                .collect(),
        )
    }
}
