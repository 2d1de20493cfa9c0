//! `progrape_gravity_*`: the typed gravity API ([`crate::gravity::Gravity`]) for C.

use std::ffi::{c_char, c_int};

use super::{Fail, bad, ffi, slice, slice_mut, state, text};
use crate::gravity::{Gravity, Softening};
use crate::spec::DeviceSpec;

/// An open gravity pipeline on a device (opaque).
pub struct PrograpeGravity {
    g: Gravity,
}

/// `n` positions as rows of three.
fn rows(x: &[f64]) -> Vec<[f64; 3]> {
    x.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
}

/// # Safety
/// `g` must be null or a handle from [`progrape_gravity_open`] not yet closed.
unsafe fn handle<'a>(g: *mut PrograpeGravity) -> Result<&'a mut PrograpeGravity, Fail> {
    if g.is_null() {
        return Err(state(
            "a null gravity handle: open one with progrape_gravity_open",
        ));
    }
    // SAFETY: a live handle by the caller's contract, used by one thread at a time.
    Ok(unsafe { &mut *g })
}

/// Opens `device` (a device spec: `auto`, `mock`, `mock:K`, `vfio:ADDR`, `emulator`,
/// `native`; NULL or "" for `PROGRAPE_DEVICE`, else `auto`) with the gravity pipeline
/// `pipeline` (a shipped name such as `gravity_g5`, or a `.pgb` path; NULL for
/// `gravity_g5`) and stores the handle in `*out`. The range starts at the pipeline's
/// default (`gravity_g5`: [-1, 1), mmin 0.01).
///
/// # Safety
/// `device` and `pipeline` must be null or NUL-terminated strings; `out` must be a valid
/// pointer to a handle pointer.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn progrape_gravity_open(
    device: *const c_char,
    pipeline: *const c_char,
    out: *mut *mut PrograpeGravity,
) -> c_int {
    ffi(|| {
        if out.is_null() {
            return Err(bad("`out` is a null pointer"));
        }
        // SAFETY: null or NUL-terminated, by the contract.
        let dev = unsafe { text(device, "device") }?;
        // SAFETY: as above.
        let pipe = unsafe { text(pipeline, "pipeline") }?;
        let spec = match dev.as_deref().map(str::trim) {
            None | Some("") => DeviceSpec::from_env()?,
            Some(s) => s.parse()?,
        };
        let mut g = Gravity::open(&spec, pipe.as_deref().unwrap_or("gravity_g5"))?;
        let r = g.default_range()?;
        g.set_range(r.xmin, r.xmax, r.mmin)?;
        let h = Box::into_raw(Box::new(PrograpeGravity { g }));
        // SAFETY: `out` is non-null and writable by the contract.
        unsafe { *out = h };
        Ok(())
    })
}

/// Closes a handle (NULL is ignored). The handle must not be used again.
///
/// # Safety
/// `g` must be null or a handle from [`progrape_gravity_open`] not yet closed.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn progrape_gravity_close(g: *mut PrograpeGravity) -> c_int {
    ffi(|| {
        if !g.is_null() {
            // SAFETY: a live handle made by Box::into_raw, closed once by the contract.
            drop(unsafe { Box::from_raw(g) });
        }
        Ok(())
    })
}

/// Sets the range of positions `[xmin, xmax)` and the smallest mass `mmin` (as
/// `g5_set_range`). Every separation must stay under `(xmax - xmin) / 2`. The j-particles
/// must be set again afterwards.
///
/// # Safety
/// `g` must be a live handle.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn progrape_gravity_set_range(
    g: *mut PrograpeGravity,
    xmin: f64,
    xmax: f64,
    mmin: f64,
) -> c_int {
    ffi(|| {
        // SAFETY: a live handle by the contract.
        let h = unsafe { handle(g) }?;
        Ok(h.g.set_range(xmin, xmax, mmin)?)
    })
}

/// Sets `n` j-particles: positions `x` (`3 n` values, x y z per particle) and masses `m`
/// (`n`). They stay on the device for every following force call until replaced. On
/// error the previous j-particles stay. `*below_mmin` (if not NULL) gets the count of
/// masses below mmin (their forces fall under the accumulator's resolution).
///
/// # Safety
/// `g` must be a live handle, `x` and `m` point to `3 n` and `n` doubles, `below_mmin`
/// null or writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn progrape_gravity_set_j(
    g: *mut PrograpeGravity,
    n: usize,
    x: *const f64,
    m: *const f64,
    below_mmin: *mut usize,
) -> c_int {
    ffi(|| {
        // SAFETY: a live handle by the contract.
        let h = unsafe { handle(g) }?;
        // SAFETY: `3 n` readable doubles by the contract.
        let x = unsafe { slice(x, 3 * n, "x") }?;
        // SAFETY: `n` readable doubles by the contract.
        let m = unsafe { slice(m, n, "m") }?;
        let rep = h.g.set_j(&rows(x), m)?;
        if !below_mmin.is_null() {
            // SAFETY: non-null and writable by the contract.
            unsafe { *below_mmin = rep.below_mmin };
        }
        Ok(())
    })
}

/// Forces on `n` i-particles at `x` (`3 n` values) from the j-particles: accelerations
/// into `a` (`3 n`), potentials into `p` (`n`, positive, with the self term; NULL to skip;
/// zeros for pipelines without a potential). Softening: `eps` (`n` values, one per
/// particle) or, when `eps` is NULL, `eps_all` for all. Nothing is written on error.
///
/// # Safety
/// `g` must be a live handle; `x`, `a` point to `3 n` doubles, `eps` and `p` to `n` (or
/// are null).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn progrape_gravity_forces(
    g: *mut PrograpeGravity,
    n: usize,
    x: *const f64,
    eps: *const f64,
    eps_all: f64,
    a: *mut f64,
    p: *mut f64,
) -> c_int {
    ffi(|| {
        // SAFETY: a live handle by the contract.
        let h = unsafe { handle(g) }?;
        // SAFETY: `3 n` readable doubles by the contract.
        let x = unsafe { slice(x, 3 * n, "x") }?;
        let soft = if eps.is_null() {
            Softening::All(eps_all)
        } else {
            // SAFETY: `n` readable doubles by the contract.
            Softening::PerParticle(unsafe { slice(eps, n, "eps") }?.to_vec())
        };
        // SAFETY: `3 n` writable doubles by the contract.
        let a = unsafe { slice_mut(a, 3 * n, "a") }?;
        let f = h.g.forces(&rows(x), &soft)?;
        for (o, v) in a.chunks_exact_mut(3).zip(&f.a) {
            o.copy_from_slice(v);
        }
        if !p.is_null() {
            // SAFETY: `n` writable doubles by the contract.
            let p = unsafe { slice_mut(p, n, "p") }?;
            match &f.p {
                Some(v) => p.copy_from_slice(v),
                None => p.fill(0.0),
            }
        }
        Ok(())
    })
}

/// i-particles the device computes at once (all boards' pipelines), into `*out`.
///
/// # Safety
/// `g` must be a live handle, `out` writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn progrape_gravity_pipelines(
    g: *mut PrograpeGravity,
    out: *mut usize,
) -> c_int {
    ffi(|| {
        // SAFETY: a live handle by the contract.
        let h = unsafe { handle(g) }?;
        let v = h.g.pipelines()?;
        // SAFETY: writable by the contract.
        let o = unsafe { slice_mut(out, 1, "out") }?;
        o[0] = v;
        Ok(())
    })
}

/// j-particles of one j-memory load, into `*out` (more are summed over several loads).
///
/// # Safety
/// `g` must be a live handle, `out` writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn progrape_gravity_jmem_depth(
    g: *mut PrograpeGravity,
    out: *mut usize,
) -> c_int {
    ffi(|| {
        // SAFETY: a live handle by the contract.
        let h = unsafe { handle(g) }?;
        let v = h.g.jmem_depth()?;
        // SAFETY: writable by the contract.
        let o = unsafe { slice_mut(out, 1, "out") }?;
        o[0] = v;
        Ok(())
    })
}
