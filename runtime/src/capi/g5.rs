//! The GRAPE-5 calls (`gp5util.h`): `g5_open` ... `g5_get_force`, the multi-board `MC`
//! variants with a device id first, and the Fortran aliases with a trailing underscore
//! (every argument by reference).
//!
//! Conventions as GRAPE-5: G = 1, `a_i = sum_j m_j (x_j - x_i) / (r^2 + eps_i^2)^(3/2)`,
//! the potential positive (`p_i = sum_j m_j / (r^2 + eps_i^2)^(1/2)`, with the self term
//! when i is among the j), `adr` an offset into the j-memory, any number of i-particles
//! per call (split over the pipelines and boards by the library).
//!
//! Environment: `PROGRAPE_DEVICE` (a device spec, default `auto`), `PROGRAPE_BITSTREAM`
//! (the gravity pipeline: a shipped name or a `.pgb` path, default `gravity_g5`),
//! `PROGRAPE_ON_ERROR` (`exit`, the default: a failing call prints its message to stderr
//! and exits with status 1, since a simulation must not go on with stale forces;
//! `continue`: it prints, returns, and leaves the message to `progrape_last_error()`).
//!
//! Devices: `g5_open()` opens every board of the spec as one device (i split over them);
//! `g5_openMC(devid)` opens board `devid` alone (`mock:K`: one of K mock boards;
//! `vfio:A,B`: the devid-th address), `g5_get_number_of_boards()` says how many.

use std::ffi::c_int;
use std::sync::{Mutex, MutexGuard};

use super::{Fail, PROGRAPE_OK, bad, count, ffi, last_error, slice, slice_mut, state};
use crate::gravity::{Forces, Gravity, Softening};
use crate::spec::DeviceSpec;

/// The environment variable naming the gravity pipeline.
pub const BITSTREAM_ENV: &str = "PROGRAPE_BITSTREAM";
/// The environment variable choosing what a failing `g5_*` call does.
pub const ON_ERROR_ENV: &str = "PROGRAPE_ON_ERROR";

/// Device id of `g5_open` (all boards together).
const ALL: usize = usize::MAX;

/// One open GRAPE-5 device.
struct G5 {
    g: Gravity,
    xj: Vec<[f64; 3]>,
    mj: Vec<f64>,
    /// `g5_set_n`.
    n: usize,
    /// j changed since the device last got it.
    dirty: bool,
    xi: Vec<[f64; 3]>,
    /// Per i-particle eps^2 of `g5_set_xei`, or eps of `g5_set_eps`.
    soft_i: Option<Softening>,
    eps_all: f64,
    forces: Option<Forces>,
}

struct Table {
    devices: Vec<(usize, G5)>,
}

static TABLE: Mutex<Table> = Mutex::new(Table {
    devices: Vec::new(),
});

fn table() -> MutexGuard<'static, Table> {
    // A panic inside a call leaves the table usable (each call checks its inputs first).
    TABLE.lock().unwrap_or_else(|p| p.into_inner())
}

fn spec() -> Result<DeviceSpec, Fail> {
    Ok(DeviceSpec::from_env()?)
}

fn spec_of(devid: usize) -> Result<DeviceSpec, Fail> {
    let s = spec()?;
    if devid == ALL {
        return Ok(s);
    }
    if devid >= s.boards() {
        return Err(bad(format!(
            "device id {devid}: `{s}` has {} board(s), ids 0 to {}",
            s.boards(),
            s.boards() - 1
        )));
    }
    Ok(match s {
        DeviceSpec::Mock { .. } => DeviceSpec::Mock { boards: 1 },
        DeviceSpec::Vfio(list) => DeviceSpec::Vfio(vec![list[devid]]),
        other => other,
    })
}

fn open(devid: usize) -> Result<(), Fail> {
    let mut t = table();
    if t.devices.iter().any(|(d, _)| *d == devid) {
        return Err(state(if devid == ALL {
            "g5_open: already open (g5_close it first)".to_string()
        } else {
            format!("g5_openMC({devid}): already open")
        }));
    }
    let spec = spec_of(devid)?;
    let pipeline = std::env::var(BITSTREAM_ENV).unwrap_or_else(|_| "gravity_g5".to_string());
    let pipeline = if pipeline.trim().is_empty() {
        "gravity_g5".to_string()
    } else {
        pipeline
    };
    let mut g = Gravity::open(&spec, &pipeline)?;
    let r = g.default_range()?;
    g.set_range(r.xmin, r.xmax, r.mmin)?;
    tracing::info!(device = %g.backend().describe(), pipeline, "g5_open");
    t.devices.push((
        devid,
        G5 {
            g,
            xj: Vec::new(),
            mj: Vec::new(),
            n: 0,
            dirty: true,
            xi: Vec::new(),
            soft_i: None,
            eps_all: 0.0,
            forces: None,
        },
    ));
    Ok(())
}

fn with<T>(devid: usize, f: impl FnOnce(&mut G5) -> Result<T, Fail>) -> Result<T, Fail> {
    let mut t = table();
    let d = t
        .devices
        .iter_mut()
        .find(|(d, _)| *d == devid)
        .map(|(_, g)| g)
        .ok_or_else(|| {
            state(if devid == ALL {
                "the device is not open: call g5_open first".to_string()
            } else {
                format!("device {devid} is not open: call g5_openMC({devid}) first")
            })
        })?;
    f(d)
}

/// Whether failing `g5_*` calls return (`PROGRAPE_ON_ERROR=continue`) instead of exiting.
fn keep_going() -> bool {
    std::env::var(ON_ERROR_ENV).is_ok_and(|v| v.trim().eq_ignore_ascii_case("continue"))
}

/// Runs a `g5_*` call: on failure the message goes to stderr and the process exits with
/// status 1, unless `PROGRAPE_ON_ERROR=continue`.
fn call(name: &str, f: impl FnOnce() -> Result<(), Fail>) {
    if ffi(f) != PROGRAPE_OK {
        eprintln!("libprogrape: {name}: {}", last_error());
        if !keep_going() {
            eprintln!(
                "libprogrape: exiting with status 1 (set {ON_ERROR_ENV}=continue to go on and \
                 read progrape_last_error())"
            );
            std::process::exit(1);
        }
    }
}

/// As [`call`] for calls returning a count (0 on a failure that continues).
fn call_int(name: &str, f: impl FnOnce() -> Result<usize, Fail>) -> c_int {
    let mut out = 0;
    call(name, || {
        let v = f()?;
        out = c_int::try_from(v).unwrap_or(c_int::MAX);
        Ok(())
    });
    out
}

fn devid(id: c_int) -> Result<usize, Fail> {
    count(id, "devid")
}

fn rows(x: &[[f64; 3]]) -> Vec<[f64; 3]> {
    x.to_vec()
}

impl G5 {
    fn set_xmj(&mut self, adr: usize, x: &[[f64; 3]], m: &[f64]) -> Result<(), Fail> {
        let end = adr
            .checked_add(x.len())
            .filter(|&e| e <= crate::session::DEFAULT_MAX_PARTICLES)
            .ok_or_else(|| {
                bad(format!(
                    "adr {adr} + nj {}: the library holds at most {} j-particles",
                    x.len(),
                    crate::session::DEFAULT_MAX_PARTICLES
                ))
            })?;
        if self.xj.len() < end {
            self.xj.resize(end, [0.0; 3]);
            self.mj.resize(end, 0.0);
        }
        self.xj[adr..end].copy_from_slice(x);
        self.mj[adr..end].copy_from_slice(m);
        self.dirty = true;
        Ok(())
    }

    fn set_n(&mut self, n: usize) -> Result<(), Fail> {
        if n != self.n {
            self.n = n;
            self.dirty = true;
        }
        Ok(())
    }

    fn run(&mut self) -> Result<(), Fail> {
        self.forces = None;
        if self.n > self.xj.len() {
            return Err(bad(format!(
                "g5_set_n({}) but only {} j-particles were set with g5_set_xmj",
                self.n,
                self.xj.len()
            )));
        }
        if self.dirty {
            self.g.set_j(&self.xj[..self.n], &self.mj[..self.n])?;
            self.dirty = false;
        }
        let soft = match &self.soft_i {
            Some(s) => s.clone(),
            None => Softening::All(self.eps_all),
        };
        self.forces = Some(self.g.forces(&self.xi, &soft)?);
        Ok(())
    }

    fn get_force(&self, a: &mut [[f64; 3]], p: Option<&mut [f64]>) -> Result<(), Fail> {
        let f = self
            .forces
            .as_ref()
            .ok_or_else(|| state("no forces: call g5_run after g5_set_xi"))?;
        if a.len() > f.a.len() {
            return Err(bad(format!(
                "g5_get_force({}) but g5_run computed {} i-particles",
                a.len(),
                f.a.len()
            )));
        }
        a.copy_from_slice(&f.a[..a.len()]);
        if let Some(p) = p {
            match &f.p {
                Some(v) => p.copy_from_slice(&v[..p.len()]),
                None => p.fill(0.0),
            }
        }
        Ok(())
    }
}

/// # Safety
/// `x` must point to `n` rows of three doubles (or be null with `n` 0).
unsafe fn xrows<'a>(x: *const [f64; 3], n: usize, what: &str) -> Result<&'a [[f64; 3]], Fail> {
    // SAFETY: by the caller's contract.
    unsafe { slice(x, n, what) }
}

// ---------------------------------------------------------------- the calls, by device id

fn open_mc(id: c_int) {
    call("g5_openMC", || open(devid(id)?));
}

fn close_id(id: usize) -> Result<(), Fail> {
    let mut t = table();
    t.devices.retain(|(d, _)| *d != id);
    Ok(())
}

fn set_range_id(id: usize, xmin: f64, xmax: f64, mmin: f64) -> Result<(), Fail> {
    with(id, |d| {
        d.g.set_range(xmin, xmax, mmin)?;
        d.dirty = true;
        d.forces = None;
        Ok(())
    })
}

unsafe fn set_xmj_id(
    id: usize,
    adr: c_int,
    nj: c_int,
    x: *const [f64; 3],
    m: *const f64,
) -> Result<(), Fail> {
    let (adr, nj) = (count(adr, "adr")?, count(nj, "nj")?);
    // SAFETY: `nj` rows by the C contract.
    let x = unsafe { xrows(x, nj, "xj") }?;
    // SAFETY: `nj` doubles by the C contract.
    let m = unsafe { slice(m, nj, "mj") }?;
    with(id, |d| d.set_xmj(adr, x, m))
}

unsafe fn set_xi_id(
    id: usize,
    ni: c_int,
    x: *const [f64; 3],
    eps2: Option<*const f64>,
) -> Result<(), Fail> {
    let ni = count(ni, "ni")?;
    // SAFETY: `ni` rows by the C contract.
    let x = unsafe { xrows(x, ni, "xi") }?;
    let e2 = match eps2 {
        // SAFETY: `ni` doubles by the C contract.
        Some(e) => Some(unsafe { slice(e, ni, "eps2") }?.to_vec()),
        None => None,
    };
    with(id, |d| {
        d.xi = rows(x);
        if let Some(e2) = e2 {
            d.soft_i = Some(Softening::Squared(e2));
        } else if let Some(Softening::PerParticle(v)) = &d.soft_i
            && v.len() != ni
        {
            // g5_set_eps for another count: the one-for-all eps again.
            d.soft_i = None;
        } else if matches!(d.soft_i, Some(Softening::Squared(_))) {
            d.soft_i = None;
        }
        d.forces = None;
        Ok(())
    })
}

unsafe fn get_force_id(id: usize, ni: c_int, a: *mut [f64; 3], p: *mut f64) -> Result<(), Fail> {
    let ni = count(ni, "ni")?;
    // SAFETY: `ni` rows by the C contract.
    let a = unsafe { slice_mut(a, ni, "a") }?;
    let p = if p.is_null() {
        None
    } else {
        // SAFETY: `ni` doubles by the C contract.
        Some(unsafe { slice_mut(p, ni, "p") }?)
    };
    with(id, |d| {
        // Written only when the whole result is there: compute into scratch first.
        let mut sa = vec![[0.0; 3]; a.len()];
        let mut sp = p.as_ref().map(|p| vec![0.0; p.len()]);
        d.get_force(&mut sa, sp.as_deref_mut())?;
        a.copy_from_slice(&sa);
        if let (Some(p), Some(sp)) = (p, sp) {
            p.copy_from_slice(&sp);
        }
        Ok(())
    })
}

unsafe fn force_on_x_id(
    id: usize,
    x: *const [f64; 3],
    eps2: Option<*const f64>,
    a: *mut [f64; 3],
    p: *mut f64,
    ni: c_int,
) -> Result<(), Fail> {
    // SAFETY: forwarded C contract.
    unsafe { set_xi_id(id, ni, x, eps2) }?;
    with(id, |d| d.run())?;
    // SAFETY: forwarded C contract.
    unsafe { get_force_id(id, ni, a, p) }
}

// ---------------------------------------------------------------- exported: one device

/// Opens the device (all boards of `PROGRAPE_DEVICE` together) with the pipeline of
/// `PROGRAPE_BITSTREAM`.
#[unsafe(no_mangle)]
pub extern "C" fn g5_open() {
    call("g5_open", || open(ALL));
}

/// Closes the device.
#[unsafe(no_mangle)]
pub extern "C" fn g5_close() {
    call("g5_close", || close_id(ALL));
}

/// Sets the range of positions and the smallest mass.
#[unsafe(no_mangle)]
pub extern "C" fn g5_set_range(xmin: f64, xmax: f64, mmin: f64) {
    call("g5_set_range", || set_range_id(ALL, xmin, xmax, mmin));
}

/// Sets eps (not eps^2) of every i-particle.
#[unsafe(no_mangle)]
pub extern "C" fn g5_set_eps_to_all(eps: f64) {
    call("g5_set_eps_to_all", || {
        with(ALL, |d| {
            d.eps_all = eps;
            d.soft_i = None;
            Ok(())
        })
    });
}

/// Sets eps (not eps^2) per i-particle, for the following `g5_set_xi` of `ni` particles.
///
/// # Safety
/// `eps` must point to `ni` doubles.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn g5_set_eps(ni: c_int, eps: *const f64) {
    call("g5_set_eps", || {
        let ni = count(ni, "ni")?;
        // SAFETY: `ni` doubles by the contract.
        let e = unsafe { slice(eps, ni, "eps") }?.to_vec();
        with(ALL, |d| {
            d.soft_i = Some(Softening::PerParticle(e));
            Ok(())
        })
    });
}

/// Writes `nj` j-particles at offset `adr` of the j-memory.
///
/// # Safety
/// `xj` must point to `nj` rows of three doubles, `mj` to `nj` doubles.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn g5_set_xmj(adr: c_int, nj: c_int, xj: *const [f64; 3], mj: *const f64) {
    // SAFETY: forwarded C contract.
    call("g5_set_xmj", || unsafe { set_xmj_id(ALL, adr, nj, xj, mj) });
}

/// Sets the number of j-particles the runs use.
#[unsafe(no_mangle)]
pub extern "C" fn g5_set_n(n: c_int) {
    call("g5_set_n", || {
        let n = count(n, "n")?;
        with(ALL, |d| d.set_n(n))
    });
}

/// Sets `ni` i-particles (any number).
///
/// # Safety
/// `xi` must point to `ni` rows of three doubles.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn g5_set_xi(ni: c_int, xi: *const [f64; 3]) {
    // SAFETY: forwarded C contract.
    call("g5_set_xi", || unsafe { set_xi_id(ALL, ni, xi, None) });
}

/// Sets `ni` i-particles with eps^2 each.
///
/// # Safety
/// `xi` must point to `ni` rows of three doubles, `eps2` to `ni` doubles.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn g5_set_xei(ni: c_int, xi: *const [f64; 3], eps2: *const f64) {
    // SAFETY: forwarded C contract.
    call("g5_set_xei", || unsafe {
        set_xi_id(ALL, ni, xi, Some(eps2))
    });
}

/// Computes the forces on the i-particles.
#[unsafe(no_mangle)]
pub extern "C" fn g5_run() {
    call("g5_run", || with(ALL, |d| d.run()));
}

/// Reads the forces and potentials of the first `ni` i-particles.
///
/// # Safety
/// `a` must point to `ni` rows of three doubles, `p` to `ni` doubles (or be null).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn g5_get_force(ni: c_int, a: *mut [f64; 3], p: *mut f64) {
    // SAFETY: forwarded C contract.
    call("g5_get_force", || unsafe { get_force_id(ALL, ni, a, p) });
}

/// `g5_set_xi`, `g5_run` and `g5_get_force` for `ni` particles.
///
/// # Safety
/// `x` and `a` must point to `ni` rows of three doubles, `p` to `ni` doubles.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn g5_calculate_force_on_x(
    x: *const [f64; 3],
    a: *mut [f64; 3],
    p: *mut f64,
    ni: c_int,
) {
    // SAFETY: forwarded C contract.
    call("g5_calculate_force_on_x", || unsafe {
        force_on_x_id(ALL, x, None, a, p, ni)
    });
}

/// As `g5_calculate_force_on_x` with eps^2 per particle.
///
/// # Safety
/// As `g5_calculate_force_on_x`; `eps2` must point to `ni` doubles.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn g5_calculate_force_on_xe(
    x: *const [f64; 3],
    eps2: *const f64,
    a: *mut [f64; 3],
    p: *mut f64,
    ni: c_int,
) {
    // SAFETY: forwarded C contract.
    call("g5_calculate_force_on_xe", || unsafe {
        force_on_x_id(ALL, x, Some(eps2), a, p, ni)
    });
}

/// i-particles computed at once (all boards).
#[unsafe(no_mangle)]
pub extern "C" fn g5_get_number_of_pipelines() -> c_int {
    call_int("g5_get_number_of_pipelines", || {
        with(ALL, |d| Ok(d.g.pipelines()?))
    })
}

/// j-particles of one j-memory load (the library sums more over several loads).
#[unsafe(no_mangle)]
pub extern "C" fn g5_get_jmemsize() -> c_int {
    call_int("g5_get_jmemsize", || with(ALL, |d| Ok(d.g.jmem_depth()?)))
}

/// Boards `PROGRAPE_DEVICE` names (ids of the `MC` calls: 0 to this minus one).
#[unsafe(no_mangle)]
pub extern "C" fn g5_get_number_of_boards() -> c_int {
    call_int("g5_get_number_of_boards", || Ok(spec()?.boards()))
}

// ---------------------------------------------------------------- exported: by device id

/// Opens board `devid` alone.
#[unsafe(no_mangle)]
pub extern "C" fn g5_openMC(devid: c_int) {
    open_mc(devid);
}

/// Closes board `devid`.
#[unsafe(no_mangle)]
pub extern "C" fn g5_closeMC(id: c_int) {
    call("g5_closeMC", || close_id(devid(id)?));
}

/// `g5_set_range` of board `devid`.
#[unsafe(no_mangle)]
pub extern "C" fn g5_set_rangeMC(id: c_int, xmin: f64, xmax: f64, mmin: f64) {
    call("g5_set_rangeMC", || {
        set_range_id(devid(id)?, xmin, xmax, mmin)
    });
}

/// `g5_set_eps_to_all` of board `devid`.
#[unsafe(no_mangle)]
pub extern "C" fn g5_set_eps_to_allMC(id: c_int, eps: f64) {
    call("g5_set_eps_to_allMC", || {
        with(devid(id)?, |d| {
            d.eps_all = eps;
            d.soft_i = None;
            Ok(())
        })
    });
}

/// `g5_set_xmj` of board `devid`.
///
/// # Safety
/// As `g5_set_xmj`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn g5_set_xmjMC(
    id: c_int,
    adr: c_int,
    nj: c_int,
    xj: *const [f64; 3],
    mj: *const f64,
) {
    // SAFETY: forwarded C contract.
    call("g5_set_xmjMC", || unsafe {
        set_xmj_id(devid(id)?, adr, nj, xj, mj)
    });
}

/// `g5_set_n` of board `devid`.
#[unsafe(no_mangle)]
pub extern "C" fn g5_set_nMC(id: c_int, n: c_int) {
    call("g5_set_nMC", || {
        let n = count(n, "n")?;
        with(devid(id)?, |d| d.set_n(n))
    });
}

/// `g5_set_xi` of board `devid`.
///
/// # Safety
/// As `g5_set_xi`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn g5_set_xiMC(id: c_int, ni: c_int, xi: *const [f64; 3]) {
    // SAFETY: forwarded C contract.
    call("g5_set_xiMC", || unsafe {
        set_xi_id(devid(id)?, ni, xi, None)
    });
}

/// `g5_set_xei` of board `devid`.
///
/// # Safety
/// As `g5_set_xei`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn g5_set_xeiMC(id: c_int, ni: c_int, xi: *const [f64; 3], eps2: *const f64) {
    // SAFETY: forwarded C contract.
    call("g5_set_xeiMC", || unsafe {
        set_xi_id(devid(id)?, ni, xi, Some(eps2))
    });
}

/// `g5_run` of board `devid`.
#[unsafe(no_mangle)]
pub extern "C" fn g5_runMC(id: c_int) {
    call("g5_runMC", || with(devid(id)?, |d| d.run()));
}

/// `g5_get_force` of board `devid`.
///
/// # Safety
/// As `g5_get_force`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn g5_get_forceMC(id: c_int, ni: c_int, a: *mut [f64; 3], p: *mut f64) {
    // SAFETY: forwarded C contract.
    call("g5_get_forceMC", || unsafe {
        get_force_id(devid(id)?, ni, a, p)
    });
}

/// `g5_calculate_force_on_x` of board `devid`.
///
/// # Safety
/// As `g5_calculate_force_on_x`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn g5_calculate_force_on_xMC(
    id: c_int,
    x: *const [f64; 3],
    a: *mut [f64; 3],
    p: *mut f64,
    ni: c_int,
) {
    // SAFETY: forwarded C contract.
    call("g5_calculate_force_on_xMC", || unsafe {
        force_on_x_id(devid(id)?, x, None, a, p, ni)
    });
}

/// `g5_calculate_force_on_xe` of board `devid`.
///
/// # Safety
/// As `g5_calculate_force_on_xe`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn g5_calculate_force_on_xeMC(
    id: c_int,
    x: *const [f64; 3],
    eps2: *const f64,
    a: *mut [f64; 3],
    p: *mut f64,
    ni: c_int,
) {
    // SAFETY: forwarded C contract.
    call("g5_calculate_force_on_xeMC", || unsafe {
        force_on_x_id(devid(id)?, x, Some(eps2), a, p, ni)
    });
}

/// `g5_get_number_of_pipelines` of board `devid`.
#[unsafe(no_mangle)]
pub extern "C" fn g5_get_number_of_pipelinesMC(id: c_int) -> c_int {
    call_int("g5_get_number_of_pipelinesMC", || {
        with(devid(id)?, |d| Ok(d.g.pipelines()?))
    })
}

/// `g5_get_jmemsize` of board `devid`.
#[unsafe(no_mangle)]
pub extern "C" fn g5_get_jmemsizeMC(id: c_int) -> c_int {
    call_int("g5_get_jmemsizeMC", || {
        with(devid(id)?, |d| Ok(d.g.jmem_depth()?))
    })
}

// ---------------------------------------------------------------- Fortran aliases

/// Reads a Fortran argument (by reference).
///
/// # Safety
/// `p` must be null or point to a readable value.
unsafe fn arg<T: Copy>(p: *const T) -> Result<T, Fail> {
    if p.is_null() {
        return Err(bad("a null argument from Fortran"));
    }
    // SAFETY: non-null and readable by the contract.
    Ok(unsafe { *p })
}

/// Reads one Fortran argument or reports the error as the C call would.
///
/// # Safety
/// `p` must be null or point to a readable value.
unsafe fn farg<T: Copy + Default>(name: &str, p: *const T) -> T {
    let mut v = T::default();
    // SAFETY: forwarded contract.
    call(name, || unsafe { arg(p) }.map(|x| v = x));
    v
}

/// `g5_open` for Fortran.
#[unsafe(no_mangle)]
pub extern "C" fn g5_open_() {
    g5_open();
}

/// `g5_close` for Fortran.
#[unsafe(no_mangle)]
pub extern "C" fn g5_close_() {
    g5_close();
}

/// `g5_set_range` for Fortran.
///
/// # Safety
/// Arguments by reference.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn g5_set_range_(xmin: *const f64, xmax: *const f64, mmin: *const f64) {
    // SAFETY: by-reference argument.
    let a = unsafe { farg("g5_set_range_", xmin) };
    // SAFETY: by-reference argument.
    let b = unsafe { farg("g5_set_range_", xmax) };
    // SAFETY: by-reference argument.
    let c = unsafe { farg("g5_set_range_", mmin) };
    g5_set_range(a, b, c);
}

/// `g5_set_eps_to_all` for Fortran.
///
/// # Safety
/// Arguments by reference.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn g5_set_eps_to_all_(eps: *const f64) {
    // SAFETY: by-reference argument.
    g5_set_eps_to_all(unsafe { farg("g5_set_eps_to_all_", eps) });
}

/// `g5_set_eps` for Fortran.
///
/// # Safety
/// Arguments by reference; `eps` as in C.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn g5_set_eps_(ni: *const c_int, eps: *const f64) {
    // SAFETY: by-reference argument.
    let ni = unsafe { farg("g5_set_eps_", ni) };
    // SAFETY: the C contract.
    unsafe { g5_set_eps(ni, eps) };
}

/// `g5_set_xmj` for Fortran.
///
/// # Safety
/// Arguments by reference; arrays as in C.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn g5_set_xmj_(
    adr: *const c_int,
    nj: *const c_int,
    xj: *const [f64; 3],
    mj: *const f64,
) {
    // SAFETY: by-reference argument.
    let adr = unsafe { farg("g5_set_xmj_", adr) };
    // SAFETY: by-reference argument.
    let nj = unsafe { farg("g5_set_xmj_", nj) };
    // SAFETY: the C contract.
    unsafe { g5_set_xmj(adr, nj, xj, mj) };
}

/// `g5_set_n` for Fortran.
///
/// # Safety
/// Arguments by reference.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn g5_set_n_(n: *const c_int) {
    // SAFETY: by-reference argument.
    g5_set_n(unsafe { farg("g5_set_n_", n) });
}

/// `g5_set_xi` for Fortran.
///
/// # Safety
/// Arguments by reference; arrays as in C.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn g5_set_xi_(ni: *const c_int, xi: *const [f64; 3]) {
    // SAFETY: by-reference argument.
    let ni = unsafe { farg("g5_set_xi_", ni) };
    // SAFETY: the C contract.
    unsafe { g5_set_xi(ni, xi) };
}

/// `g5_set_xei` for Fortran.
///
/// # Safety
/// Arguments by reference; arrays as in C.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn g5_set_xei_(ni: *const c_int, xi: *const [f64; 3], eps2: *const f64) {
    // SAFETY: by-reference argument.
    let ni = unsafe { farg("g5_set_xei_", ni) };
    // SAFETY: the C contract.
    unsafe { g5_set_xei(ni, xi, eps2) };
}

/// `g5_run` for Fortran.
#[unsafe(no_mangle)]
pub extern "C" fn g5_run_() {
    g5_run();
}

/// `g5_get_force` for Fortran.
///
/// # Safety
/// Arguments by reference; arrays as in C.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn g5_get_force_(ni: *const c_int, a: *mut [f64; 3], p: *mut f64) {
    // SAFETY: by-reference argument.
    let ni = unsafe { farg("g5_get_force_", ni) };
    // SAFETY: the C contract.
    unsafe { g5_get_force(ni, a, p) };
}

/// `g5_calculate_force_on_x` for Fortran.
///
/// # Safety
/// Arguments by reference; arrays as in C.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn g5_calculate_force_on_x_(
    x: *const [f64; 3],
    a: *mut [f64; 3],
    p: *mut f64,
    ni: *const c_int,
) {
    // SAFETY: by-reference argument.
    let ni = unsafe { farg("g5_calculate_force_on_x_", ni) };
    // SAFETY: the C contract.
    unsafe { g5_calculate_force_on_x(x, a, p, ni) };
}

/// `g5_calculate_force_on_xe` for Fortran.
///
/// # Safety
/// Arguments by reference; arrays as in C.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn g5_calculate_force_on_xe_(
    x: *const [f64; 3],
    eps2: *const f64,
    a: *mut [f64; 3],
    p: *mut f64,
    ni: *const c_int,
) {
    // SAFETY: by-reference argument.
    let ni = unsafe { farg("g5_calculate_force_on_xe_", ni) };
    // SAFETY: the C contract.
    unsafe { g5_calculate_force_on_xe(x, eps2, a, p, ni) };
}

/// `g5_get_number_of_pipelines` for Fortran.
#[unsafe(no_mangle)]
pub extern "C" fn g5_get_number_of_pipelines_() -> c_int {
    g5_get_number_of_pipelines()
}

/// `g5_get_jmemsize` for Fortran.
#[unsafe(no_mangle)]
pub extern "C" fn g5_get_jmemsize_() -> c_int {
    g5_get_jmemsize()
}

/// `g5_get_number_of_boards` for Fortran.
#[unsafe(no_mangle)]
pub extern "C" fn g5_get_number_of_boards_() -> c_int {
    g5_get_number_of_boards()
}

/// `g5_openMC` for Fortran.
///
/// # Safety
/// Arguments by reference.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn g5_openmc_(id: *const c_int) {
    // SAFETY: by-reference argument.
    g5_openMC(unsafe { farg("g5_openmc_", id) });
}

/// `g5_closeMC` for Fortran.
///
/// # Safety
/// Arguments by reference.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn g5_closemc_(id: *const c_int) {
    // SAFETY: by-reference argument.
    g5_closeMC(unsafe { farg("g5_closemc_", id) });
}

/// `g5_runMC` for Fortran.
///
/// # Safety
/// Arguments by reference.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn g5_runmc_(id: *const c_int) {
    // SAFETY: by-reference argument.
    g5_runMC(unsafe { farg("g5_runmc_", id) });
}

/// `g5_set_xmjMC` for Fortran.
///
/// # Safety
/// Arguments by reference; arrays as in C.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn g5_set_xmjmc_(
    id: *const c_int,
    adr: *const c_int,
    nj: *const c_int,
    xj: *const [f64; 3],
    mj: *const f64,
) {
    let n = "g5_set_xmjmc_";
    // SAFETY: by-reference argument.
    let id = unsafe { farg(n, id) };
    // SAFETY: by-reference argument.
    let adr = unsafe { farg(n, adr) };
    // SAFETY: by-reference argument.
    let nj = unsafe { farg(n, nj) };
    // SAFETY: the C contract.
    unsafe { g5_set_xmjMC(id, adr, nj, xj, mj) };
}

/// `g5_set_nMC` for Fortran.
///
/// # Safety
/// Arguments by reference.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn g5_set_nmc_(id: *const c_int, nj: *const c_int) {
    // SAFETY: by-reference argument.
    let id = unsafe { farg("g5_set_nmc_", id) };
    // SAFETY: by-reference argument.
    let nj = unsafe { farg("g5_set_nmc_", nj) };
    g5_set_nMC(id, nj);
}

/// `g5_set_xiMC` for Fortran.
///
/// # Safety
/// Arguments by reference; arrays as in C.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn g5_set_ximc_(id: *const c_int, ni: *const c_int, xi: *const [f64; 3]) {
    // SAFETY: by-reference argument.
    let id = unsafe { farg("g5_set_ximc_", id) };
    // SAFETY: by-reference argument.
    let ni = unsafe { farg("g5_set_ximc_", ni) };
    // SAFETY: the C contract.
    unsafe { g5_set_xiMC(id, ni, xi) };
}

/// `g5_get_forceMC` for Fortran.
///
/// # Safety
/// Arguments by reference; arrays as in C.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn g5_get_forcemc_(
    id: *const c_int,
    ni: *const c_int,
    a: *mut [f64; 3],
    p: *mut f64,
) {
    // SAFETY: by-reference argument.
    let id = unsafe { farg("g5_get_forcemc_", id) };
    // SAFETY: by-reference argument.
    let ni = unsafe { farg("g5_get_forcemc_", ni) };
    // SAFETY: the C contract.
    unsafe { g5_get_forceMC(id, ni, a, p) };
}
