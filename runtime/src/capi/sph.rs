//! `progrape_sph_*`: the typed SPH API ([`crate::sph::Sph`]) for C.
//!
//! A handle owns its device (one board session, the emulator or float64) and the scheme
//! (ideal gas of index gamma, a neighbour algorithm). Particles are passed per call as
//! flat arrays in the caller's order: `x`, `v` with three values per particle, `m`, `u`,
//! `h` with one. Every call validates all of them first (naming the particle in the last
//! error) and writes none of its outputs on error.

use std::ffi::{c_char, c_int};

use super::{
    Fail, PROGRAPE_ERR_DEVICE, PROGRAPE_ERR_INPUT, bad, ffi, slice, slice_mut, state, text,
};
use crate::session::{Session, Target};
use crate::spec::DeviceSpec;
use crate::sph::{Algorithm, Device, Emulators, Particles, Sph, SphError};

/// `algorithm` of [`progrape_sph_open`]: every i against every j.
pub const PROGRAPE_SPH_DIRECT: c_int = 0;
/// `algorithm` of [`progrape_sph_open`]: one j-list per i-particle (the seed's algorithm A).
pub const PROGRAPE_SPH_A: c_int = 1;
/// `algorithm` of [`progrape_sph_open`]: one j-list per group of about `n_group`
/// i-particles (the seed's algorithm B).
pub const PROGRAPE_SPH_B: c_int = 2;

/// The device a handle owns.
enum Owned {
    Board(Box<Session>),
    Emulator(Box<Emulators>),
    Native,
}

/// An SPH scheme on a device (opaque).
pub struct PrograpeSph {
    sph: Sph,
    dev: Owned,
}

impl PrograpeSph {
    fn device(&mut self) -> Device<'_> {
        match &mut self.dev {
            Owned::Board(s) => Device::Board(s),
            Owned::Emulator(e) => Device::Emulator(e),
            Owned::Native => Device::Native { threads: 0 },
        }
    }
}

impl From<SphError> for Fail {
    fn from(e: SphError) -> Fail {
        let status = match &e {
            SphError::Runtime(r) => super::status_of(r),
            SphError::Group { source, .. } => match source.as_ref() {
                SphError::Runtime(r) => super::status_of(r),
                _ => PROGRAPE_ERR_INPUT,
            },
            _ => PROGRAPE_ERR_INPUT,
        };
        Fail {
            status,
            msg: e.to_string(),
        }
    }
}

/// # Safety
/// `s` must be null or a handle from [`progrape_sph_open`] not yet closed.
unsafe fn handle<'a>(s: *mut PrograpeSph) -> Result<&'a mut PrograpeSph, Fail> {
    if s.is_null() {
        return Err(state("a null SPH handle: open one with progrape_sph_open"));
    }
    // SAFETY: a live handle by the caller's contract, used by one thread at a time.
    Ok(unsafe { &mut *s })
}

/// `n` rows of three from `3 n` values.
fn rows(x: &[f64]) -> Vec<[f64; 3]> {
    x.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
}

/// The particles of a call, copied from the caller's arrays.
///
/// # Safety
/// `x`, `v` must point to `3 n` doubles, `m`, `u`, `h` to `n`.
unsafe fn particles(
    n: usize,
    x: *const f64,
    v: *const f64,
    m: *const f64,
    u: *const f64,
    h: *const f64,
) -> Result<Particles, Fail> {
    let n3 = n
        .checked_mul(3)
        .ok_or_else(|| bad(format!("n = {n} particles: too many")))?;
    // SAFETY: `3 n` readable doubles by the contract.
    let x = unsafe { slice(x, n3, "x") }?;
    // SAFETY: `3 n` readable doubles by the contract.
    let v = unsafe { slice(v, n3, "v") }?;
    // SAFETY: `n` readable doubles by the contract.
    let m = unsafe { slice(m, n, "m") }?;
    // SAFETY: `n` readable doubles by the contract.
    let u = unsafe { slice(u, n, "u") }?;
    // SAFETY: `n` readable doubles by the contract.
    let h = unsafe { slice(h, n, "h") }?;
    let p = Particles {
        x: rows(x),
        v: rows(v),
        m: m.to_vec(),
        u: u.to_vec(),
        h: h.to_vec(),
    };
    Ok(p)
}

/// Opens `device` (`auto`, `mock`, `vfio:ADDR` for one board, `emulator`, `native`; NULL
/// or "" for `PROGRAPE_DEVICE`, else `auto`) for SPH with an ideal gas of index `gamma`
/// (> 1) and the neighbour algorithm `algorithm` ([`PROGRAPE_SPH_DIRECT`],
/// [`PROGRAPE_SPH_A`], [`PROGRAPE_SPH_B`] with groups of about `n_group` particles; the
/// seed found 100 - 200 best), and stores the handle in `*out`. The stages use the
/// shipped `sph_density` / `sph_force` pipelines. SPH runs on one board: `mock:K` with K
/// > 1 and several vfio addresses are refused.
///
/// # Safety
/// `device` must be null or a NUL-terminated string; `out` a valid pointer to a handle
/// pointer.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn progrape_sph_open(
    device: *const c_char,
    gamma: f64,
    algorithm: c_int,
    n_group: usize,
    out: *mut *mut PrograpeSph,
) -> c_int {
    ffi(|| {
        if out.is_null() {
            return Err(bad("`out` is a null pointer"));
        }
        let algorithm = match algorithm {
            PROGRAPE_SPH_DIRECT => Algorithm::Direct,
            PROGRAPE_SPH_A => Algorithm::A,
            PROGRAPE_SPH_B => Algorithm::B { n_group },
            other => {
                return Err(bad(format!(
                    "algorithm = {other}: give PROGRAPE_SPH_DIRECT (0), PROGRAPE_SPH_A (1) or \
                     PROGRAPE_SPH_B (2)"
                )));
            }
        };
        let sph = Sph::new(gamma, algorithm)?;
        // SAFETY: null or NUL-terminated, by the contract.
        let dev = unsafe { text(device, "device") }?;
        let spec = match dev.as_deref().map(str::trim) {
            None | Some("") => DeviceSpec::from_env()?,
            Some(s) => s.parse()?,
        };
        let one_board = |what: String| Fail {
            status: PROGRAPE_ERR_DEVICE,
            msg: format!("{what}: the SPH calls drive one board; give mock or one vfio address"),
        };
        let dev = match spec {
            DeviceSpec::Auto => Owned::Board(Box::new(Session::open(Target::Auto)?)),
            DeviceSpec::Mock { boards: 1 } => {
                Owned::Board(Box::new(Session::open(Target::Mock(Default::default()))?))
            }
            DeviceSpec::Mock { boards } => return Err(one_board(format!("mock:{boards}"))),
            DeviceSpec::Vfio(list) if list.len() == 1 => {
                Owned::Board(Box::new(Session::open(Target::Vfio(list[0]))?))
            }
            DeviceSpec::Vfio(list) => {
                return Err(one_board(format!("{} vfio addresses", list.len())));
            }
            DeviceSpec::Emulator => {
                Owned::Emulator(Box::new(Emulators::shipped(pgr::emu::Evaluator::Fast {
                    threads: 0,
                    block: 0,
                })?))
            }
            // SPH has one native backend, the float64 reference: `native:fast` differs from
            // `native` in the gravity kernel only.
            DeviceSpec::Native | DeviceSpec::NativeFast => Owned::Native,
        };
        let h = Box::into_raw(Box::new(PrograpeSph { sph, dev }));
        // SAFETY: `out` is non-null and writable by the contract.
        unsafe { *out = h };
        Ok(())
    })
}

/// Sets the artificial viscosity's `alpha` and `beta` (eq. 10 of the seed; a new handle
/// has 1 and 2) for the handle's later stage-2 calls. Both must be finite and at least 0,
/// and `beta > 0` unless both are 0 (no viscosity): the pipeline carries alpha as
/// `alpha / beta`. On error the handle keeps its values.
///
/// # Safety
/// `s` must be a live handle from [`progrape_sph_open`].
#[unsafe(no_mangle)]
pub unsafe extern "C" fn progrape_sph_set_viscosity(
    s: *mut PrograpeSph,
    alpha: f64,
    beta: f64,
) -> c_int {
    ffi(|| {
        // SAFETY: a live handle by the contract.
        let hd = unsafe { handle(s) }?;
        hd.sph = hd.sph.with_viscosity(alpha, beta)?;
        Ok(())
    })
}

/// Closes a handle (NULL is ignored). The handle must not be used again.
///
/// # Safety
/// `s` must be null or a handle from [`progrape_sph_open`] not yet closed.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn progrape_sph_close(s: *mut PrograpeSph) -> c_int {
    ffi(|| {
        if !s.is_null() {
            // SAFETY: a live handle made by Box::into_raw, closed once by the contract.
            drop(unsafe { Box::from_raw(s) });
        }
        Ok(())
    })
}

/// Stage 1 alone (the neighbour search of the handle's algorithm, then `sph_density`) for
/// `n` particles: density `rho` (`n`), `div v` (`divv`, `n`), `curl v` (`curlv`, `3 n`)
/// and the neighbour count within `2 h_ij` including the particle itself (`nnb`, `n`).
/// Any output may be NULL to skip it. Nothing is written on error.
///
/// # Safety
/// `s` a live handle; `x`, `v` point to `3 n` doubles, `m`, `u`, `h` to `n`; the outputs
/// null or writable arrays of the lengths above.
#[unsafe(no_mangle)]
#[allow(clippy::too_many_arguments)]
pub unsafe extern "C" fn progrape_sph_density(
    s: *mut PrograpeSph,
    n: usize,
    x: *const f64,
    v: *const f64,
    m: *const f64,
    u: *const f64,
    h: *const f64,
    rho: *mut f64,
    divv: *mut f64,
    curlv: *mut f64,
    nnb: *mut f64,
) -> c_int {
    ffi(|| {
        // SAFETY: a live handle by the contract.
        let hd = unsafe { handle(s) }?;
        // SAFETY: the input arrays by the contract.
        let p = unsafe { particles(n, x, v, m, u, h) }?;
        let sph = hd.sph;
        let plan = sph.plan(&p)?;
        let d = sph.density(&mut hd.device(), &p, &plan)?;
        // SAFETY: the four outputs are null or writable for their lengths by the contract.
        unsafe { write_density(&d, n, rho, divv, curlv, nnb) }
    })
}

/// Writes stage 1's results to the non-null outputs.
///
/// # Safety
/// Each pointer null or writable for its length (`n`, `n`, `3 n`, `n`).
unsafe fn write_density(
    d: &crate::sph::Density,
    n: usize,
    rho: *mut f64,
    divv: *mut f64,
    curlv: *mut f64,
    nnb: *mut f64,
) -> Result<(), Fail> {
    if !rho.is_null() {
        // SAFETY: writable by the contract.
        unsafe { slice_mut(rho, n, "rho") }?.copy_from_slice(&d.rho);
    }
    if !divv.is_null() {
        // SAFETY: writable by the contract.
        let o = unsafe { slice_mut(divv, n, "divv") }?;
        for (k, r) in o.iter_mut().enumerate() {
            *r = d.div_v(k);
        }
    }
    if !curlv.is_null() {
        // SAFETY: writable by the contract.
        let o = unsafe { slice_mut(curlv, 3 * n, "curlv") }?;
        for (k, r) in o.chunks_exact_mut(3).enumerate() {
            r.copy_from_slice(&d.curl_v(k));
        }
    }
    if !nnb.is_null() {
        // SAFETY: writable by the contract.
        unsafe { slice_mut(nnb, n, "nnb") }?.copy_from_slice(&d.nnb);
    }
    Ok(())
}

/// One force evaluation (neighbour search, stage 1, the host step between the stages,
/// stage 2) for `n` particles: accelerations into `a` (`3 n`) and `du/dt` into `dudt`
/// (`n`); stage 1's results into `rho`, `divv`, `curlv`, `nnb` as
/// [`progrape_sph_density`] (each may be NULL). Nothing is written on error.
///
/// # Safety
/// As [`progrape_sph_density`]; `a` and `dudt` writable for `3 n` and `n` doubles.
#[unsafe(no_mangle)]
#[allow(clippy::too_many_arguments)]
pub unsafe extern "C" fn progrape_sph_step(
    s: *mut PrograpeSph,
    n: usize,
    x: *const f64,
    v: *const f64,
    m: *const f64,
    u: *const f64,
    h: *const f64,
    a: *mut f64,
    dudt: *mut f64,
    rho: *mut f64,
    divv: *mut f64,
    curlv: *mut f64,
    nnb: *mut f64,
) -> c_int {
    ffi(|| {
        // SAFETY: a live handle by the contract.
        let hd = unsafe { handle(s) }?;
        // SAFETY: the input arrays by the contract.
        let p = unsafe { particles(n, x, v, m, u, h) }?;
        let n3 = 3 * n;
        // SAFETY: writable by the contract (checked before any work).
        let a = unsafe { slice_mut(a, n3, "a") }?;
        // SAFETY: as above.
        let dudt = unsafe { slice_mut(dudt, n, "dudt") }?;
        let sph = hd.sph;
        let r = sph.step(&mut hd.device(), &p)?;
        for (o, v) in a.chunks_exact_mut(3).zip(&r.forces.a) {
            o.copy_from_slice(v);
        }
        dudt.copy_from_slice(&r.forces.dudt);
        // SAFETY: the four outputs are null or writable for their lengths by the contract.
        unsafe { write_density(&r.density, n, rho, divv, curlv, nnb) }
    })
}

/// Adapts the smoothing lengths `h` (`n`, read and, on success, written) to `target`
/// neighbours within `tol`, for at most `max_iter` rounds of stage 1 (see
/// `progrape::sph::Sph::adapt_h`); `*rounds` (if not NULL) gets the rounds taken. On error
/// (a particle still off after `max_iter` rounds, bad input) `h` keeps the caller's values.
///
/// # Safety
/// `s` a live handle; `x`, `v` point to `3 n` doubles, `m`, `u` to `n`, `h` to `n`
/// writable doubles; `rounds` null or writable.
#[unsafe(no_mangle)]
#[allow(clippy::too_many_arguments)]
pub unsafe extern "C" fn progrape_sph_adapt_h(
    s: *mut PrograpeSph,
    n: usize,
    x: *const f64,
    v: *const f64,
    m: *const f64,
    u: *const f64,
    h: *mut f64,
    target: f64,
    tol: f64,
    max_iter: usize,
    rounds: *mut usize,
) -> c_int {
    ffi(|| {
        // SAFETY: a live handle by the contract.
        let hd = unsafe { handle(s) }?;
        // SAFETY: the input arrays by the contract (h read through its const view).
        let mut p = unsafe { particles(n, x, v, m, u, h.cast_const()) }?;
        // SAFETY: `n` writable doubles by the contract.
        let h_out = unsafe { slice_mut(h, n, "h") }?;
        let sph = hd.sph;
        let (_, k) = sph.adapt_h(&mut hd.device(), &mut p, target, tol, max_iter)?;
        h_out.copy_from_slice(&p.h);
        if !rounds.is_null() {
            // SAFETY: non-null and writable by the contract.
            unsafe { *rounds = k };
        }
        Ok(())
    })
}
