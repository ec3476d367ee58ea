//! shearjam's kernel on a microcontroller: 64 disks of the paper's mixture
//! under a fixed shear stress, from the same seeded start as the host's f64
//! run, for `K` Heun steps in `f32` and in the fixed-point `Fix`; prints the
//! total strain, the strain rate and the energy per particle after the last
//! step over semihosting, then exits QEMU.
//!
//! - Cortex-M3 (`thumbv7m-none-eabi`, QEMU `-machine lm3s6965evb`): both
//!   scalar types. No FPU: `f32` is soft float, like `Fix`'s 64-bit integer
//!   arithmetic.
//! - Cortex-M0 (`thumbv6m-none-eabi`, QEMU `-machine microbit`, 16 KiB RAM):
//!   the fixed-point type only.
//!
//! The start is drawn in `f64` (`rand_pcg`, seed [`SEED`]) exactly as the
//! host draws it, then rounded to the scalar type: the runs differ from the
//! host's only by the type's rounding. `tests/firmware.rs` compares the
//! printed lines with the host's f64 run.
//!
//! Everything lives on the stack: the coordinates, radii and work arrays of
//! one type at a time, and a `CellList<N, 16>` (36 cells of the 64 are used
//! at this density). The stack is painted before each run and the peak
//! printed as `ram_bytes` (what the run needed of the RAM, .bss included).

#![no_std]
#![no_main]

use cortex_m_rt::entry;
use cortex_m_semihosting::{debug, hprintln, syscall};
use panic_semihosting as _;
use rand_core::SeedableRng;
use shearjam_kernel::{
    bidisperse_disk_area, bidisperse_radii, box_for_density, random_positions, CellList, Fix,
    LeesEdwards, Params, Scalar, System, WORK_PER_PARTICLE,
};

/// Disks: 64, or `SHEARJAM_FIRMWARE_N` at build time (for the RAM
/// measurements).
const N: usize = env_usize(option_env!("SHEARJAM_FIRMWARE_N"), 64);
/// Cells of the cell list: enough for the box at any N (it needs about
/// 0.55 N at this density).
const CELLS: usize = N;
/// Packing fraction of the start.
const RHO: f64 = 0.80;
/// Applied shear stress.
const SIGMA: f64 = 1e-2;
/// Time step (half of Heun's limit or less in this state).
const DT: f64 = 0.02;
/// Steps: 200, or `SHEARJAM_FIRMWARE_STEPS` at build time.
const K: usize = env_usize(option_env!("SHEARJAM_FIRMWARE_STEPS"), 200);

/// Which types run: `SHEARJAM_FIRMWARE_TYPES` at build time, `f32`, `fix`
/// or (the default) both; one type alone gives its flash size. The
/// Cortex-M0 build runs `fix` only.
const TYPES: &str = match option_env!("SHEARJAM_FIRMWARE_TYPES") {
    Some(t) => t,
    None => "both",
};

const fn same(a: &str, b: &str) -> bool {
    let (a, b) = (a.as_bytes(), b.as_bytes());
    if a.len() != b.len() {
        return false;
    }
    let mut i = 0;
    while i < a.len() {
        if a[i] != b[i] {
            return false;
        }
        i += 1;
    }
    true
}
const RUN_F32: bool = !cfg!(armv6m) && (same(TYPES, "f32") || same(TYPES, "both"));
const RUN_FIX: bool = same(TYPES, "fix") || same(TYPES, "both");

/// A decimal build-time setting, or `default`.
const fn env_usize(v: Option<&str>, default: usize) -> usize {
    let Some(v) = v else {
        return default;
    };
    let b = v.as_bytes();
    let (mut i, mut n) = (0, 0);
    while i < b.len() {
        assert!(
            b[i].is_ascii_digit(),
            "a build-time setting must be a decimal number"
        );
        n = n * 10 + (b[i] - b'0') as usize;
        i += 1;
    }
    n
}

/// Stack painting, to measure the RAM a run needs: everything lives on the
/// stack (`.bss` holds 8 bytes), so the peak stack depth is the RAM used.
mod stack {
    const PAINT: u32 = 0x5AFE_C0DE;
    extern "C" {
        // From cortex-m-rt's link.x: the end of .bss/.data and the top of RAM.
        static __sheap: u32;
        static _stack_start: u32;
    }
    fn bounds() -> (usize, usize) {
        // Only the addresses of the linker symbols are taken.
        (
            core::ptr::addr_of!(__sheap) as usize,
            core::ptr::addr_of!(_stack_start) as usize,
        )
    }
    /// Paints the free RAM below the current stack pointer (less a margin
    /// for this function's own frame).
    #[inline(never)]
    pub fn paint() {
        let (low, _) = bounds();
        let sp = cortex_m::register::msp::read() as usize - 256;
        let mut a = (low + 3) & !3;
        while a < sp {
            // SAFETY: [low, sp) is RAM no one uses: above .bss, below the
            // live stack.
            unsafe { core::ptr::write_volatile(a as *mut u32, PAINT) };
            a += 4;
        }
    }
    /// Bytes of RAM the stack has reached since [`paint`], plus .data/.bss.
    pub fn peak() -> usize {
        let (low, top) = bounds();
        let mut a = (low + 3) & !3;
        // SAFETY: reads of RAM between the end of .bss and the stack top.
        while a < top && unsafe { core::ptr::read_volatile(a as *const u32) } == PAINT {
            a += 4;
        }
        let ram_start = 0x2000_0000;
        top - a + (low - ram_start)
    }
}
/// Seed of the start.
const SEED: u64 = 7;

/// Host time since the program started, in centiseconds (semihosting
/// `SYS_CLOCK`): the emulator's wall time, not the target's cycles.
fn centiseconds() -> isize {
    // SAFETY: SYS_CLOCK takes no argument and only reads the host clock.
    unsafe { syscall!(CLOCK) as isize }
}

#[inline(never)]
fn run<S: Scalar>(x0: &[f64; N], y0: &[f64; N], lx: f64, ly: f64) {
    let geom = LeesEdwards::new(S::from_f64(lx), S::from_f64(ly), S::zero()).unwrap();
    let (mut x, mut y, mut r) = ([S::zero(); N], [S::zero(); N], [S::zero(); N]);
    for i in 0..N {
        x[i] = geom.wrap_x(S::from_f64(x0[i]));
        y[i] = geom.wrap_y(S::from_f64(y0[i]));
    }
    bidisperse_radii(&mut r);
    let mut work = [S::zero(); WORK_PER_PARTICLE * N];
    let params = Params::stress(S::from_f64(SIGMA));
    let mut sys = System::new(
        geom,
        params,
        &mut x[..],
        &mut y[..],
        &mut r[..],
        &mut work[..],
    )
    .unwrap();
    let mut cells: CellList<CELLS, 16> = CellList::new();
    let dt = S::from_f64(DT);
    let t0 = centiseconds();
    for k in 0..K {
        if let Err(e) = sys.step(&mut cells, dt) {
            hprintln!(
                "error type={} step={} {} ram_bytes={}",
                S::NAME,
                k,
                e,
                stack::peak()
            );
            debug::exit(debug::EXIT_FAILURE);
        }
    }
    let t1 = centiseconds();
    let m = sys.measure(&mut cells).unwrap();
    hprintln!(
        "result type={} steps={} strain={:e} gamma_dot={:e} energy_per_particle={:e} \
         centiseconds={} ram_bytes={}",
        S::NAME,
        K,
        sys.geometry().total_strain(),
        m.gamma_dot.to_f64(),
        m.energy.to_f64() / N as f64,
        t1 - t0,
        stack::peak()
    );
}

#[entry]
fn main() -> ! {
    let (lx, ly) = box_for_density(bidisperse_disk_area(N), RHO, 1.0);
    let geom = LeesEdwards::new(lx, ly, 0.0).unwrap();
    let (mut x0, mut y0) = ([0.0f64; N], [0.0f64; N]);
    random_positions(
        &mut rand_pcg::Pcg64::seed_from_u64(SEED),
        &geom,
        &mut x0,
        &mut y0,
    );
    hprintln!(
        "shearjam-firmware n={} rho={:e} sigma={:e} dt={:e} steps={} seed={}",
        N,
        RHO,
        SIGMA,
        DT,
        K,
        SEED
    );
    #[cfg(not(target_arch = "arm"))]
    compile_error!("the firmware builds for the thumb targets only");
    // Cortex-M3 and up: both types; the Cortex-M0 board has 16 KiB of RAM
    // and no FPU, and runs the fixed-point type.
    if RUN_F32 {
        stack::paint();
        run::<f32>(&x0, &y0, lx, ly);
    }
    if RUN_FIX {
        stack::paint();
        run::<Fix>(&x0, &y0, lx, ly);
    }
    debug::exit(debug::EXIT_SUCCESS);
    // Not reached under QEMU (the exit ends the emulation); on a board
    // without a debugger, sleep.
    loop {
        cortex_m::asm::wfi();
    }
}
