//! The Sod scene: Sod's shock tube in 3D SPH on the SPH pipelines at a chosen mantissa
//! width, judged by the exact Riemann solution at t = 0.15.
//!
//! Physics: an ideal gas (gamma = 1.4) at rest, density 1 and pressure 1 for x < 0,
//! density 0.125 and pressure 0.1 for x > 0. At t = 0.15 a rarefaction fans out over
//! `-0.177 < x < -0.011`, the contact sits at `x = 0.139` and the shock at `x = 0.263`
//! (`riemann`, Toro's test 1). The seed paper's section 4.1 ran this problem with the SPH
//! pipelines at several mantissa widths (exponent 8 bits) on the emulator and chose 16
//! bits: its L1 errors against the exact solution were, for density and internal energy,
//! 2.556e-2 and 1.003e-2 in double, 2.548e-2 and 9.995e-3 at 16 bits; at 8 bits the
//! density showed artificial oscillations. The paper gives neither N nor its setup.
//!
//! Our choices, modelling only what the question (does a narrow mantissa change the
//! answer?) needs:
//! - **Particles, equal masses.** Cubic lattices: spacing `dl` on the left and `dr = 2 dl`
//!   on the right, so that equal masses `m = dl^3` give the density ratio 8. The tube
//!   `-0.5 < x < 0.5` has a square cross-section of side `W = ny dr`.
//! - **Periodic across the tube by periodic images (ghosts).** The SPH API has no periodic
//!   box, so every evaluation adds copies of the particles near a side
//!   face (`1.05 (h_j + h_max)`), shifted by `+-W` in y and z (corners too, and further
//!   shells when h exceeds W). Images are j-particles only: their
//!   stage-1 results are copied from their originals, and no pipeline computes anything
//!   for them as i (their i entries are removed from the plan's groups).
//! - **Walls at the tube's ends.** Six lattice layers beyond each end, frozen at their
//!   initial state (v = 0, u and h fixed). Their density is computed by stage 1 like the
//!   gas's, so that the gas next to them sees the same SPH density as the bulk and feels
//!   no spurious force; they get no stage 2. By t = 0.15 no wave reaches them (the
//!   rarefaction head is at -0.177, the shock at 0.263).
//! - **Smoothing lengths** `h_i = eta (m / rho_i)^(1/3)` with eta = 1.6 (about 140
//!   neighbours within 2h), from the density of the previous evaluation: no extra stage-1
//!   rounds per step. Why so many: the flow is one-dimensional, so a lattice expanding in
//!   the rarefaction stretches only along x (spacing `dl / rho`) while h grows as
//!   `rho^(-1/3)`. With eta = 1.2 the left star region had barely one neighbour layer
//!   along x within 2h, and the run converged to a wrong state (left star density 0.52
//!   instead of 0.426, a pressure jump at the contact; L1 density 2.3e-2 at right spacing
//!   1/32 and 2.7e-2 at 1/64, float64). eta = 1.6 gives 1.07e-2 at 1/32; eta = 2.0
//!   smooths more (1.66e-2).
//! - **Time integration**: kick-drift-kick with a predicted velocity and energy for the
//!   force evaluation (GADGET-2's scheme): `v += a dt/2, u += du dt/2; x += v dt;` the
//!   force from the predicted `v + a dt, u + du dt`, then the second half kicks. One
//!   density and one force evaluation per step. A global step from the Courant condition
//!   with the viscosity's signal speed (Monaghan 1989), `dt = C min_i h_i / (c_i + 1.2
//!   (alpha c_i + beta h_i |div v_i|))` (alpha = 1, beta = 2 as in `sph_force.pgdl`), C =
//!   0.3, the last step cut to end at t = 0.15.
//! - **Neighbours**: algorithm B with groups of 16 (the emulator evaluates i in lanes of 8,
//!   which per-particle lists of A would leave idle; groups of 64 evaluated twice the
//!   pairs of 16 here, 9.2e6 against 4.7e6 per step at the default resolution).
//! - **Error measures** at t = 0.15: L1 errors of density, velocity, pressure and internal
//!   energy, `sum_i V_i |q_i - q_exact(x_i)| / sum_i V_i` over the gas particles with
//!   their volumes `V_i = m / rho_i` (the integral `int |q - q_exact| dx / L` of a grid
//!   code); and the total variation of velocity and pressure over the plateau `x_tail + h_L <
//!   x < x_shock - h_R` (u and p are constant from the rarefaction's tail through
//!   the contact to the shock), the particles taken in order of x, relative to the exact
//!   plateau value: spurious oscillations raise it.

use std::path::Path;

use pgr::emu::Evaluator;
use progrape::sph::{Algorithm, Density, Device, Emulators, Particles, Pipelines, Plan, Sph};
use progrape_bitstreams::Bitstream;
use progrape_bitstreams::pgb::BuildOptions;
use progrape_bitstreams::shipped::{overrides_of, pgdl_dir};

use crate::riemann::Riemann;

/// The adiabatic index of Sod's problem.
pub const GAMMA: f64 = 1.4;
/// End time.
pub const T_END: f64 = 0.15;
/// Lattice layers of each wall.
pub const WALL_LAYERS: usize = 6;
/// The viscosity's alpha and beta this run uses (the default of `progrape::sph::Sph`,
/// `pgr::sph::Viscosity::default()`), for the Courant condition.
const ALPHA: f64 = 1.0;
const BETA: f64 = 2.0;

/// Where the SPH arithmetic is done.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Width {
    /// The SPH pipelines with this many mantissa bits (exponent 8), on the emulator.
    Mantissa(u32),
    /// float64 on the host (`Device::Native`).
    F64,
}

impl Width {
    /// The name in tables and file names: `m16`, `f64`.
    pub fn name(self) -> String {
        match self {
            Width::Mantissa(n) => format!("m{n}"),
            Width::F64 => "f64".into(),
        }
    }

    /// Parses `16` (or `m16`) and `f64` (or `native`).
    pub fn parse(s: &str) -> Result<Width, String> {
        let s = s.trim();
        if s == "f64" || s == "native" {
            return Ok(Width::F64);
        }
        let n: u32 = s
            .trim_start_matches('m')
            .parse()
            .map_err(|_| format!("width `{s}`: give a mantissa width (4 .. 22) or f64"))?;
        if !(4..=22).contains(&n) {
            return Err(format!(
                "mantissa width {n}: the SPH pipelines take 4 .. 22 bits (at 23, float32's \
                 width, a value takes 33 bits and sph_force's j-particle 24 words, beyond \
                 the board's 16)"
            ));
        }
        Ok(Width::Mantissa(n))
    }
}

/// `sph_density` and `sph_force` rebuilt with `NMAN = mantissa` (exponent 8 as shipped).
pub fn pipelines(mantissa: u32) -> Result<Pipelines, String> {
    let m = mantissa.to_string();
    let build = |name: &str| -> Result<Vec<u8>, String> {
        let path = pgdl_dir().join(format!("{name}.pgdl"));
        let src = std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
        let mut ov: Vec<(&str, &str)> = overrides_of(name)
            .iter()
            .copied()
            .filter(|(k, _)| *k != "NMAN")
            .collect();
        ov.push(("NMAN", &m));
        let bs = Bitstream::from_pipeline(name, &src, &ov, &BuildOptions::default())
            .map_err(|e| format!("{name} at NMAN = {mantissa}: {e}"))?;
        bs.to_bytes().map_err(|e| format!("{name}: {e}"))
    };
    Pipelines::from_bytes(build("sph_density")?, build("sph_force")?).map_err(|e| e.to_string())
}

/// The emulators of [`pipelines`], `threads` threads (0: all cores).
pub fn emulators(mantissa: u32, threads: usize) -> Result<Emulators, String> {
    Emulators::new(&pipelines(mantissa)?, Evaluator::Fast { threads, block: 0 })
        .map_err(|e| e.to_string())
}

/// Settings of one run.
#[derive(Debug, Clone, PartialEq)]
pub struct SodConfig {
    /// Lattice spacing on the right (low-density) side; the left one is half of it.
    pub dr: f64,
    /// Cross-section side in right-side spacings (`W = ny dr`).
    pub ny: usize,
    /// `h = eta (m / rho)^(1/3)`.
    pub eta: f64,
    /// Courant factor.
    pub cfl: f64,
    /// End time.
    pub t_end: f64,
    /// Group size of algorithm B.
    pub n_group: usize,
    /// Threads (0: all cores).
    pub threads: usize,
}

impl Default for SodConfig {
    fn default() -> Self {
        SodConfig {
            dr: 1.0 / 32.0,
            ny: 4,
            eta: 1.6,
            cfl: 0.3,
            t_end: T_END,
            n_group: 16,
            threads: 0,
        }
    }
}

/// The gas and its walls: the state the integrator advances.
#[derive(Debug, Clone, PartialEq)]
pub struct Tube {
    /// Gas particles first (`0 .. n_gas`), then the walls' (frozen).
    pub p: Particles,
    /// Gas particles.
    pub n_gas: usize,
    /// Cross-section side.
    pub width: f64,
}

fn layers(
    out: &mut Vec<[f64; 3]>,
    d: f64,
    n_yz: usize,
    k: std::ops::Range<usize>,
    side: f64,
) -> usize {
    let before = out.len();
    for i in k {
        for j in 0..n_yz {
            for l in 0..n_yz {
                out.push([
                    side * (i as f64 + 0.5) * d,
                    (j as f64 + 0.5) * d,
                    (l as f64 + 0.5) * d,
                ]);
            }
        }
    }
    out.len() - before
}

impl Tube {
    /// Sod's initial state on the lattices of `cfg`.
    pub fn sod(cfg: &SodConfig) -> Result<Tube, String> {
        let nxr = (0.5 / cfg.dr).round() as usize;
        if cfg.ny == 0 || nxr < 2 || (nxr as f64 * cfg.dr - 0.5).abs() > 1e-9 {
            return Err(format!(
                "dr = {} and ny = {}: need 0.5 / dr a whole number of at least 2, ny >= 1",
                cfg.dr, cfg.ny
            ));
        }
        let (dl, dr) = (0.5 * cfg.dr, cfg.dr);
        let m = dl * dl * dl;
        let (u_l, u_r) = (1.0 / ((GAMMA - 1.0) * 1.0), 0.1 / ((GAMMA - 1.0) * 0.125));
        let mut x = Vec::new();
        let mut u = Vec::new();
        let mut h = Vec::new();
        let mut put = |x: &mut Vec<[f64; 3]>, d: f64, n_yz, k, side: f64, uu: f64| {
            let n = layers(x, d, n_yz, k, side);
            u.extend(std::iter::repeat_n(uu, n));
            h.extend(std::iter::repeat_n(cfg.eta * d, n));
        };
        put(&mut x, dl, 2 * cfg.ny, 0..2 * nxr, -1.0, u_l);
        put(&mut x, dr, cfg.ny, 0..nxr, 1.0, u_r);
        let n_gas = x.len();
        put(
            &mut x,
            dl,
            2 * cfg.ny,
            2 * nxr..2 * nxr + WALL_LAYERS,
            -1.0,
            u_l,
        );
        put(&mut x, dr, cfg.ny, nxr..nxr + WALL_LAYERS, 1.0, u_r);
        let n = x.len();
        Ok(Tube {
            p: Particles {
                v: vec![[0.0; 3]; n],
                m: vec![m; n],
                x,
                u,
                h,
            },
            n_gas,
            width: cfg.ny as f64 * dr,
        })
    }
}

/// What one evaluation (stage 1, host step, stage 2) gave for the gas particles.
#[derive(Debug, Clone, PartialEq)]
pub struct Evaluation {
    /// Stage 1 of every particle of the tube (gas and walls).
    pub density: Density,
    /// Accelerations of the gas particles.
    pub a: Vec<[f64; 3]>,
    /// `du/dt` of the gas particles.
    pub dudt: Vec<f64>,
    /// Sound speeds of the gas particles.
    pub c: Vec<f64>,
    /// Particles the pipelines saw (tube and images).
    pub n_all: usize,
    /// Pair evaluations of the two stages together.
    pub pairs: u64,
}

/// Drops the i entries at global positions whose particle index is `>= limit`.
fn keep_i_below(plan: &Plan, limit: usize) -> Plan {
    let mut p = plan.clone();
    for g in &mut p.groups {
        g.i.retain(|&s| (p.cells.order[s as usize] as usize) < limit);
    }
    p.groups.retain(|g| !g.i.is_empty());
    p
}

/// The tube with its periodic images in y and z: the particles and each image's
/// original. Particle j's images are placed where they can reach a particle of the tube:
/// within `1.05 (h_j + h_max)` of the cross-section (the kernel reaches `2 h_ij = h_i +
/// h_j`; the 5 % cover the pipelines' rounding of the positions).
pub fn with_images(t: &Tube) -> Result<(Particles, Vec<usize>), String> {
    let h_max = t.p.h.iter().copied().fold(0.0, f64::max);
    let w = t.width;
    if !(h_max.is_finite() && h_max > 0.0) {
        return Err(format!("h_max = {h_max}: no images to place"));
    }
    // Shells of images: as many copies as the largest reach spans.
    let shells = (2.1 * h_max / w).ceil() as i32;
    let mut all = t.p.clone();
    let mut origin = Vec::new();
    for b in 0..t.p.len() {
        let x = t.p.x[b];
        let g = 1.05 * (t.p.h[b] + h_max);
        let inside = |c: f64| c >= -g && c < w + g;
        for sy in -shells..=shells {
            for sz in -shells..=shells {
                if sy == 0 && sz == 0 {
                    continue;
                }
                let (y, z) = (x[1] + sy as f64 * w, x[2] + sz as f64 * w);
                if inside(y) && inside(z) {
                    all.x.push([x[0], y, z]);
                    all.v.push(t.p.v[b]);
                    all.m.push(t.p.m[b]);
                    all.u.push(t.p.u[b]);
                    all.h.push(t.p.h[b]);
                    origin.push(b);
                }
            }
        }
    }
    Ok((all, origin))
}

/// One force evaluation of the tube on `dev`.
pub fn evaluate(sph: &Sph, dev: &mut Device<'_>, t: &Tube) -> Result<Evaluation, String> {
    let (all, origin) = with_images(t)?;
    let n_tube = t.p.len();
    let e = |e: progrape::sph::SphError| e.to_string();
    let plan = sph.plan(&all).map_err(e)?;
    let plan1 = keep_i_below(&plan, n_tube);
    let plan2 = keep_i_below(&plan, t.n_gas);
    let mut d = sph.density(dev, &all, &plan1).map_err(e)?;
    for (k, &o) in origin.iter().enumerate() {
        let k = n_tube + k;
        d.rho[k] = d.rho[o];
        d.rho_divv[k] = d.rho_divv[o];
        d.rho_curl[k] = d.rho_curl[o];
        d.nnb[k] = d.nnb[o];
    }
    let inputs = sph.host_step(&all, &d).map_err(e)?;
    let f = sph.force(dev, &all, &plan2, &inputs).map_err(e)?;
    let n = t.n_gas;
    d.rho.truncate(n_tube);
    d.rho_divv.truncate(n_tube);
    d.rho_curl.truncate(n_tube);
    d.nnb.truncate(n_tube);
    Ok(Evaluation {
        density: d,
        a: f.a[..n].to_vec(),
        dudt: f.dudt[..n].to_vec(),
        c: inputs[..n].iter().map(|s| s.c).collect(),
        n_all: all.len(),
        pairs: plan1.pairs() + plan2.pairs(),
    })
}

/// `y + s d`.
fn axpy(y: [f64; 3], d: [f64; 3], s: f64) -> [f64; 3] {
    [y[0] + s * d[0], y[1] + s * d[1], y[2] + s * d[2]]
}

/// `u`, or 0 (counted) when an update made it negative.
fn floor_u(u: f64, clamped: &mut usize) -> f64 {
    if u < 0.0 {
        *clamped += 1;
        0.0
    } else {
        u
    }
}

/// The Courant step (module text) of the gas particles.
pub fn courant(cfg: &SodConfig, t: &Tube, ev: &Evaluation) -> f64 {
    (0..t.n_gas)
        .map(|k| {
            let h = t.p.h[k];
            let c = ev.c[k];
            let divv = ev.density.div_v(k);
            let mu = if divv < 0.0 { h * divv.abs() } else { 0.0 };
            h / (c + 1.2 * (ALPHA * c + BETA * mu))
        })
        .fold(f64::INFINITY, f64::min)
        * cfg.cfl
}

/// One particle's profile values at the end, beside the exact solution there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Position along the tube.
    pub x: f64,
    /// Density, velocity along the tube, pressure, internal energy.
    pub q: [f64; 4],
    /// The exact solution's at `x`.
    pub exact: [f64; 4],
}

/// What one run measured.
#[derive(Debug, Clone, PartialEq)]
pub struct SodReport {
    /// Where the arithmetic was done.
    pub width: Width,
    /// Gas particles.
    pub n_gas: usize,
    /// Particles per evaluation, images and walls included.
    pub n_all: usize,
    /// Steps taken.
    pub steps: usize,
    /// The profiles at t_end, one per gas particle, in order of x.
    pub samples: Vec<Sample>,
    /// L1 errors of density, velocity, pressure, internal energy (module text).
    pub l1: [f64; 4],
    /// Total variation of velocity and pressure over the plateau, relative to u* and p*.
    pub tv: [f64; 2],
    /// Gas particles on the plateau.
    pub plateau_n: usize,
    /// Wall seconds per step.
    pub seconds_per_step: f64,
    /// Updates of u that came out negative and were set to 0 (none in the runs of
    /// `docs/scenes.md`; counted so that a run that needed it says so).
    pub clamped: usize,
    /// Mean pair evaluations per step (both stages).
    pub pairs_per_step: f64,
}

/// The names of the four profile quantities.
pub const QUANTITIES: [&str; 4] = ["density", "velocity", "pressure", "internal energy"];

/// The exact solution at `(x, t)` as density, velocity, pressure, internal energy.
pub fn exact(r: &Riemann, x: f64, t: f64) -> [f64; 4] {
    let s = r.sample(x / t);
    [s.rho, s.u, s.p, s.internal_energy(r.gamma)]
}

/// Runs the scene on `width`, calling `progress(t, t_end)` after each step.
pub fn run(
    cfg: &SodConfig,
    width: Width,
    mut progress: impl FnMut(f64, f64),
) -> Result<SodReport, String> {
    let mut tube = Tube::sod(cfg)?;
    let sph = Sph::new(
        GAMMA,
        Algorithm::B {
            n_group: cfg.n_group,
        },
    )
    .map_err(|e| e.to_string())?;
    let emu = match width {
        Width::Mantissa(n) => Some(emulators(n, cfg.threads)?),
        Width::F64 => None,
    };
    let mut dev = match &emu {
        Some(e) => Device::Emulator(e),
        None => Device::Native {
            threads: cfg.threads,
        },
    };
    let n = tube.n_gas;
    let m = tube.p.m[0];
    let start = std::time::Instant::now();
    let mut ev = evaluate(&sph, &mut dev, &tube)?;
    let mut t = 0.0;
    let mut steps = 0usize;
    let mut pairs = 0u64;
    let mut clamped = 0usize;
    while t < cfg.t_end * (1.0 - 1e-12) {
        let mut dt = courant(cfg, &tube, &ev);
        if !(dt.is_finite() && dt > 0.0) {
            return Err(format!("time step {dt} at t = {t}"));
        }
        if t + dt > cfg.t_end {
            dt = cfg.t_end - t;
        }
        let p = &mut tube.p;
        let (v0, u0) = (p.v.clone(), p.u.clone());
        for k in 0..n {
            p.v[k] = axpy(p.v[k], ev.a[k], 0.5 * dt);
            p.u[k] = floor_u(p.u[k] + 0.5 * dt * ev.dudt[k], &mut clamped);
            let x = axpy(p.x[k], p.v[k], dt);
            // Back into the cross-section (periodic in y and z).
            p.x[k] = [
                x[0],
                x[1].rem_euclid(tube.width),
                x[2].rem_euclid(tube.width),
            ];
        }
        // The force evaluation sees the velocity and energy predicted at t + dt.
        let (vh, uh) = (p.v.clone(), p.u.clone());
        for k in 0..n {
            p.v[k] = axpy(v0[k], ev.a[k], dt);
            p.u[k] = floor_u(u0[k] + dt * ev.dudt[k], &mut clamped);
            // h from the last density (one step behind).
            p.h[k] = cfg.eta * (m / ev.density.rho[k]).cbrt();
        }
        ev = evaluate(&sph, &mut dev, &tube)?;
        pairs += ev.pairs;
        let p = &mut tube.p;
        for k in 0..n {
            p.v[k] = axpy(vh[k], ev.a[k], 0.5 * dt);
            p.u[k] = floor_u(uh[k] + 0.5 * dt * ev.dudt[k], &mut clamped);
            if !p.u[k].is_finite() || p.x[k].iter().any(|c| !c.is_finite()) {
                return Err(format!(
                    "{}: particle {k} left the finite numbers at t = {t}",
                    width.name()
                ));
            }
        }
        t += dt;
        steps += 1;
        progress(t, cfg.t_end);
    }
    let seconds_per_step = start.elapsed().as_secs_f64() / steps.max(1) as f64;
    let riemann = Riemann::sod(GAMMA);
    let rho = &ev.density.rho;
    let mut samples: Vec<Sample> = (0..n)
        .map(|k| {
            let x = tube.p.x[k][0];
            let p = (GAMMA - 1.0) * rho[k] * tube.p.u[k];
            Sample {
                x,
                q: [rho[k], tube.p.v[k][0], p, tube.p.u[k]],
                exact: exact(&riemann, x, t),
            }
        })
        .collect();
    samples.sort_by(|a, b| a.x.total_cmp(&b.x));
    let mut l1 = [0.0; 4];
    let mut vol = 0.0;
    for s in &samples {
        let v = m / s.q[0];
        vol += v;
        for (l, (q, e)) in l1.iter_mut().zip(s.q.iter().zip(&s.exact)) {
            *l += v * (q - e).abs();
        }
    }
    let l1 = l1.map(|e| e / vol);
    let (tv, plateau_n) = plateau_variation(&riemann, cfg, &samples, t);
    Ok(SodReport {
        width,
        n_gas: n,
        n_all: ev.n_all,
        steps,
        samples,
        l1,
        tv,
        plateau_n,
        seconds_per_step,
        clamped,
        pairs_per_step: pairs as f64 / steps.max(1) as f64,
    })
}

/// The plateau's total variation of u and p (module text); `samples` in order of x.
pub fn plateau_variation(
    r: &Riemann,
    cfg: &SodConfig,
    samples: &[Sample],
    t: f64,
) -> ([f64; 2], usize) {
    let (lo, hi) = plateau(r, cfg, t);
    let on: Vec<&Sample> = samples.iter().filter(|s| s.x > lo && s.x < hi).collect();
    let star = [r.u_star, r.p_star];
    let mut tv = [0.0; 2];
    for w in on.windows(2) {
        for (c, q) in [1, 2].into_iter().enumerate() {
            tv[c] += (w[1].q[q] - w[0].q[q]).abs() / star[c];
        }
    }
    (tv, on.len())
}

/// The plateau of u and p at `t`: from the rarefaction's tail plus `h_L` to the shock
/// minus `h_R` (h of the initial states, one smoothing length off each edge).
pub fn plateau(r: &Riemann, cfg: &SodConfig, t: f64) -> (f64, f64) {
    let g = r.gamma;
    let c_l = r.left.sound_speed(g);
    let c_star = c_l * (r.p_star / r.left.p).powf((g - 1.0) / (2.0 * g));
    let tail = (r.u_star - c_star) * t;
    let c_r = r.right.sound_speed(g);
    let shock = c_r * ((g + 1.0) / (2.0 * g) * r.p_star / r.right.p + (g - 1.0) / (2.0 * g)).sqrt();
    let (h_l, h_r) = (cfg.eta * 0.5 * cfg.dr, cfg.eta * cfg.dr);
    (tail + h_l, shock * t - h_r)
}

/// Writes `sod_<width>.csv` (x, the four quantities, the exact four) into `dir`.
pub fn write_csv(dir: &Path, r: &SodReport) -> Result<(), String> {
    let rows: Vec<Vec<f64>> = r
        .samples
        .iter()
        .map(|s| {
            let mut row = vec![s.x];
            row.extend(s.q);
            row.extend(s.exact);
            row
        })
        .collect();
    crate::plot::csv(
        &dir.join(format!("sod_{}.csv", r.width.name())),
        &[
            "x",
            "rho",
            "vx",
            "p",
            "u",
            "rho_exact",
            "vx_exact",
            "p_exact",
            "u_exact",
        ],
        &rows,
    )
}

/// The mock's PGR engine with its arithmetic switched off: the timing model of the mock
/// board does not depend on what the chips compute, so the schedule's cost is modelled
/// without computing it twice.
struct TimingOnly(progrape_mock::pgr_engine::PgrEngine);

impl progrape_mock::Engine for TimingOnly {
    fn load(
        &mut self,
        payload: &[u8],
    ) -> Result<progrape_mock::Identity, progrape_mock::EngineError> {
        self.0.load(payload)
    }

    fn compute(
        &mut self,
        _job: &progrape_mock::Job<'_>,
        results: &mut [u64],
    ) -> Result<(), progrape_mock::EngineError> {
        results.fill(0);
        Ok(())
    }
}

/// The modelled board time of one step of the tube of `cfg` at t = 0.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoardCost {
    /// Modelled seconds of stage 1 (`sph_density`, 16 bits, as shipped).
    pub density_s: f64,
    /// Modelled seconds of stage 2 (`sph_force`).
    pub force_s: f64,
    /// Pairs the two stages evaluate.
    pub pairs: u64,
    /// Particles the pipelines see (gas, walls, images).
    pub n_all: usize,
}

/// Both stages of one evaluation on the mock board's timing model (calibrated on the
/// seed's PROGRAPE-3: `progrape_mock::TimingModel`), with the plan of the scene; the host
/// step's inputs come from a float64 stage 1 (the timing-only chips return zeros).
pub fn board_cost(cfg: &SodConfig) -> Result<BoardCost, String> {
    let tube = Tube::sod(cfg)?;
    let sph = Sph::new(
        GAMMA,
        Algorithm::B {
            n_group: cfg.n_group,
        },
    )
    .map_err(|e| e.to_string())?;
    let e = |e: progrape::sph::SphError| e.to_string();
    let (all, origin) = with_images(&tube)?;
    let plan = sph.plan(&all).map_err(e)?;
    let plan1 = keep_i_below(&plan, tube.p.len());
    let plan2 = keep_i_below(&plan, tube.n_gas);
    let mut native = Device::Native {
        threads: cfg.threads,
    };
    let mut d = sph.density(&mut native, &all, &plan1).map_err(e)?;
    for (k, &o) in origin.iter().enumerate() {
        let k = tube.p.len() + k;
        d.rho[k] = d.rho[o];
        d.rho_divv[k] = d.rho_divv[o];
        d.rho_curl[k] = d.rho_curl[o];
        d.nnb[k] = d.nnb[o];
    }
    let inputs = sph.host_step(&all, &d).map_err(e)?;
    let mock = progrape_mock::MockBoard::new(
        progrape_mock::MockConfig {
            parallel_chips: false,
            ..progrape_mock::MockConfig::default()
        },
        |_| Box::new(TimingOnly(progrape_mock::pgr_engine::PgrEngine::new())),
    )
    .map_err(|e| e.to_string())?;
    let mut s = progrape::Session::on_mock_board(mock.clone(), &progrape::OpenOptions::default())
        .map_err(|e| e.to_string())?;
    let t0 = mock.elapsed_seconds();
    sph.density(&mut Device::Board(&mut s), &all, &plan1)
        .map_err(e)?;
    let t1 = mock.elapsed_seconds();
    sph.force(&mut Device::Board(&mut s), &all, &plan2, &inputs)
        .map_err(e)?;
    let t2 = mock.elapsed_seconds();
    Ok(BoardCost {
        density_s: t1 - t0,
        force_s: t2 - t1,
        pairs: plan1.pairs() + plan2.pairs(),
        n_all: all.len(),
    })
}
