//! The Evrard scene: the adiabatic collapse of a cold gas sphere with self-gravity (A. E.
//! Evrard, MNRAS 235, 911, 1988), SPH and gravity pipelines together; kinetic, thermal,
//! potential and total energy against time.
//!
//! Set-up, in units G = M = R = 1: a sphere of `rho(r) = 1 / (2 pi r)` (mass `r^2` inside
//! r), at rest, with `u = 0.05` everywhere (thermal energy 0.05 against the potential
//! energy -2/3: cold, so it falls in), gamma = 5/3. The particles are a cubic lattice
//! clipped to the unit sphere and stretched radially, `r = r_lattice^(3/2)`, which turns
//! the uniform mass profile `r^3` into `r^2`. The collapse bounces at the centre at
//! `t ~ 0.8`; the shock runs out through the infalling gas, and the thermal energy peaks
//! near `t ~ 1.1` (maximum compression); the run goes to `t = 1.5` by default.
//!
//! Gravity: Plummer softening with one `eps` for all, tied to the smoothing lengths: the
//! smallest `h` of the initial conditions (the central particles'), fixed for the run.
//! Gravity is then not resolved finer than the hydrodynamics was at the start (a softening
//! much below h lets unresolved gravity fragment the gas, Bate and Burkert 1997, MNRAS 288,
//! 1060), and a fixed `eps` keeps the softened potential energy
//! `W = -sum_{i<j} m_i m_j / sqrt(r_ij^2 + eps^2)` the potential of the forces, so that
//! `K + U + W` is conserved by the equations of motion (a softening that followed h in
//! time would not be). W is computed in float64 from the positions at every sample.
//!
//! Precisions: `sph16` is the shipped SPH pipelines (float(8, 16)) on the emulator with a
//! gravity pipeline on the emulator (`gravity_g5` by default); `f64` is float64 for both.

use progrape::sph::{Algorithm, Particles};

use crate::gas::{COURANT, Gas, GasConfig, Hydro, eta};
use crate::gravity::{Gravity, Precision};
use crate::ics::lattice;

/// Settings of one run.
#[derive(Debug, Clone, PartialEq)]
pub struct EvrardConfig {
    /// Lattice points along a diameter (N is about `pi/6 n_diam^3`).
    pub n_diam: usize,
    /// Neighbours within `2h`.
    pub n_ngb: f64,
    /// End time.
    pub t_end: f64,
    /// Energy samples (equally spaced in time).
    pub samples: usize,
    /// Threads (0: all).
    pub threads: usize,
}

impl Default for EvrardConfig {
    fn default() -> Self {
        EvrardConfig {
            n_diam: 16,
            n_ngb: 50.0,
            t_end: 1.5,
            samples: 60,
            threads: 0,
        }
    }
}

/// The adiabatic index.
pub const GAMMA: f64 = 5.0 / 3.0;
/// The initial internal energy per unit mass.
pub const U_INIT: f64 = 0.05;
/// The pipelines' range: `|x| < XSIZE / 4` for every particle.
pub const XSIZE: f64 = 32.0;

/// Energies at one time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Energies {
    /// Time.
    pub t: f64,
    /// Kinetic.
    pub kinetic: f64,
    /// Thermal.
    pub thermal: f64,
    /// Potential (softened, float64).
    pub potential: f64,
    /// The integral of the arithmetic's energy rate so far ([`Gas::power_error`]), when
    /// measured.
    pub arithmetic: f64,
    /// The integral of its magnitude.
    pub arithmetic_abs: f64,
}

impl Energies {
    /// `K + U + W`.
    pub fn total(&self) -> f64 {
        self.kinetic + self.thermal + self.potential
    }
}

/// What one run measured.
#[derive(Debug, Clone, PartialEq)]
pub struct EvrardReport {
    /// `sph16` or `f64`.
    pub hydro: &'static str,
    /// The gravity.
    pub gravity: Precision,
    /// Particles.
    pub n: usize,
    /// The softening.
    pub eps: f64,
    /// The energies at every sample.
    pub energies: Vec<Energies>,
    /// Largest `|E - E0| / |E0|`.
    pub max_energy_error: f64,
    /// The time of the largest thermal energy (maximum compression).
    pub t_max_compression: f64,
    /// Steps taken.
    pub steps: usize,
    /// Pair evaluations per step (both SPH stages), averaged.
    pub pairs_per_step: f64,
    /// Wall seconds per step (without the arithmetic's float64 twin).
    pub seconds_per_step: f64,
    /// The particles at the end.
    pub last: Particles,
}

/// The initial particles (module text), `h` from the analytic density.
pub fn initial(cfg: &EvrardConfig) -> Particles {
    let nd = cfg.n_diam;
    let dx = 2.0 / nd as f64;
    let x: Vec<[f64; 3]> = lattice(nd, nd, nd, dx, [-1.0; 3])
        .into_iter()
        .filter_map(|p| {
            let r = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
            (r < 1.0).then(|| p.map(|c| c * r.sqrt()))
        })
        .collect();
    let n = x.len();
    let m = 1.0 / n as f64;
    let eta = eta(cfg.n_ngb);
    let h = x
        .iter()
        .map(|p| {
            let r = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
            let rho = 1.0 / (2.0 * std::f64::consts::PI * r);
            eta * (m / rho).cbrt()
        })
        .collect();
    Particles {
        v: vec![[0.0; 3]; n],
        m: vec![m; n],
        u: vec![U_INIT; n],
        h,
        x,
    }
}

/// The softened potential energy, float64 direct sum.
pub fn potential(x: &[[f64; 3]], m: &[f64], eps: f64) -> f64 {
    let e2 = eps * eps;
    let mut w = 0.0;
    for i in 0..x.len() {
        let mut s = 0.0;
        for j in i + 1..x.len() {
            let d = [0, 1, 2].map(|k| x[i][k] - x[j][k]);
            s += m[j] / (d[0] * d[0] + d[1] * d[1] + d[2] * d[2] + e2).sqrt();
        }
        w -= m[i] * s;
    }
    w
}

/// Runs the collapse with SPH on `hydro` and gravity on `gravity`; with `measure_arith`
/// the arithmetic's energy rate is measured every step against float64 (one float64
/// evaluation per step more). Calls `progress(t, t_end)` after every step.
pub fn run(
    cfg: &EvrardConfig,
    hydro: Hydro,
    gravity: Precision,
    measure_arith: bool,
    mut progress: impl FnMut(f64, f64),
) -> Result<EvrardReport, String> {
    let mut p = initial(cfg);
    let n = p.len();
    let m = p.m[0];
    // h from the SPH density of the initial particles (twice: the density of the analytic
    // h, then of the h it gives).
    let eta_v = eta(cfg.n_ngb);
    let sph =
        progrape::sph::Sph::new(GAMMA, Algorithm::B { n_group: 16 }).map_err(|e| e.to_string())?;
    for _ in 0..2 {
        let plan = sph.plan(&p).map_err(|e| e.to_string())?;
        let d = sph
            .density(
                &mut progrape::sph::Device::Native {
                    threads: cfg.threads,
                },
                &p,
                &plan,
            )
            .map_err(|e| e.to_string())?;
        for k in 0..n {
            p.h[k] = eta_v * (m / d.rho[k]).cbrt();
        }
    }
    let h_min = p.h.iter().copied().fold(f64::INFINITY, f64::min);
    let h_max = p.h.iter().copied().fold(0.0, f64::max);
    let eps = h_min;
    let grav = Gravity::new(gravity, eps, XSIZE, m)?;
    let gas_cfg = GasConfig {
        gamma: GAMMA,
        n_ngb: cfg.n_ngb,
        h_min: h_min / 8.0,
        h_max: 1.5 * h_max,
        courant: COURANT,
        algorithm: Algorithm::B { n_group: 16 },
        threads: cfg.threads,
    };
    let mut gas = Gas::new(p, gas_cfg, hydro, Some(grav))?;
    let sample = |gas: &Gas, arith: f64, arith_abs: f64| {
        let (kinetic, thermal) = gas.kinetic_thermal();
        Energies {
            t: gas.t,
            kinetic,
            thermal,
            potential: potential(&gas.p.x, &gas.p.m, eps),
            arithmetic: arith,
            arithmetic_abs: arith_abs,
        }
    };
    let mut energies = vec![sample(&gas, 0.0, 0.0)];
    let samples = cfg.samples.max(1);
    let (mut arith, mut arith_abs) = (0.0, 0.0);
    let mut busy = 0.0;
    for s in 1..=samples {
        let t_s = cfg.t_end * s as f64 / samples as f64;
        while gas.t < t_s * (1.0 - 1e-12) {
            let start = std::time::Instant::now();
            let dt = gas.step(t_s - gas.t)?;
            busy += start.elapsed().as_secs_f64();
            if measure_arith {
                let pw = gas.power_error()?;
                arith += pw * dt;
                arith_abs += pw.abs() * dt;
            }
            progress(gas.t, cfg.t_end);
        }
        energies.push(sample(&gas, arith, arith_abs));
    }
    let e0 = energies[0].total();
    let max_energy_error = energies
        .iter()
        .map(|e| ((e.total() - e0) / e0).abs())
        .fold(0.0, f64::max);
    let t_max_compression = energies
        .iter()
        .max_by(|a, b| a.thermal.total_cmp(&b.thermal))
        .map_or(0.0, |e| e.t);
    Ok(EvrardReport {
        hydro: gas.hydro_name(),
        gravity,
        n,
        eps,
        energies,
        max_energy_error,
        t_max_compression,
        steps: gas.steps,
        pairs_per_step: gas.pairs as f64 / gas.steps.max(1) as f64,
        seconds_per_step: busy / gas.steps.max(1) as f64,
        last: gas.p,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The stretched lattice has the mass profile `M(r) = r^2`: the mass fraction inside
    /// r = 1/2 is 1/4, to the lattice's sampling (N = 2100: within 2%).
    #[test]
    fn mass_profile_is_r_squared() {
        let p = initial(&EvrardConfig::default());
        let inside =
            p.x.iter()
                .filter(|x| x[0] * x[0] + x[1] * x[1] + x[2] * x[2] < 0.25)
                .count() as f64
                / p.len() as f64;
        assert!((inside - 0.25).abs() < 0.02, "{inside}");
    }

    /// The potential energy of the sphere is -2/3 (`W = -int G M(r) dM / r` with
    /// `M = r^2`), to the lattice's sampling and the softening's share.
    #[test]
    fn potential_is_two_thirds() {
        let p = initial(&EvrardConfig::default());
        let w = potential(&p.x, &p.m, 0.0);
        assert!((w + 2.0 / 3.0).abs() < 0.02, "{w}");
    }
}
