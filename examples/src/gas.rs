//! The time integration the gas scenes share (Sedov, Evrard): SPH forces from
//! [`progrape::sph`] on the emulator (the board's bits) or in float64, optional
//! self-gravity from [`crate::gravity`], a kick-drift-kick leapfrog with one global,
//! adaptive step.
//!
//! A step, from `(x, v, u)` at `t` with the accelerations `a` and `du/dt` of `t`:
//!
//! 1. `dt` from the Courant condition on every particle, `dt = C h / v_sig` with
//!    `v_sig = c + 1.2 (alpha c + beta h |div v|)` (Monaghan 1992's form with alpha = 1,
//!    beta = 2, the default of `progrape::sph::Sph`, `h |div v|` standing for the largest
//!    `mu_ij`), the acceleration condition `dt = C sqrt(h / |a|)`, and
//!    `dt = C u / |du/dt|` for cooling gas (keeps `u > 0` through the half kicks);
//! 2. half kick of `v` and `u`, drift of `x` by `dt`;
//! 3. the smoothing lengths from the last density, `h = eta (m / rho)^(1/3)` with
//!    `eta = (3 n_ngb / (4 pi))^(1/3) / 2` (`n_ngb` neighbours within `2h` of a uniform
//!    gas), kept within `[h_min, h_max]` (the scene's: a near-vacuum hot centre or an
//!    expanding edge would otherwise grow h until every list holds every particle: the
//!    lists reach `h_i + h_max`);
//! 4. forces at `t + dt` with `v` and `u` predicted by the old derivatives (the
//!    viscosity and the pressure need them at the force's time), plus gravity;
//! 5. half kick with the new derivatives.
//!
//! Energy: with `h_ij = (h_i + h_j)/2` the pipelines' pair terms are antisymmetric, and
//! `du_i/dt = sum_j m_j (pr_i + Pi_ij/2) v_ij . grad_i W_ij` makes
//! `sum_i m_i (v_i . a_i + du_i/dt) = 0` exactly in continuous time (the `pr_i` term,
//! symmetrised over the pair, is half of the momentum equation's `pr_i + pr_j`), however
//! the h change. What the scenes measure as energy error is the time integration's and the
//! arithmetic's. [`Gas::power_error`] measures the arithmetic's share directly: the rate
//! `sum_i m_i (v_i . (a_i - a64_i) + du_i/dt - du64_i/dt)` at which the pipelines' rounding
//! moves the total energy, against a float64 evaluation of the same state.

use pgr::emu::Evaluator;
use progrape::sph::{Algorithm, Device, Emulators, Particles, Sph};

use crate::gravity::{Gravity, Precision};

/// The Courant factor of the step.
pub const COURANT: f64 = 0.25;

/// `eta` of `h = eta (m / rho)^(1/3)` for `n` neighbours within `2h` of a uniform gas.
pub fn eta(n: f64) -> f64 {
    0.5 * (3.0 * n / (4.0 * std::f64::consts::PI)).cbrt()
}

/// Where the SPH stages compute.
pub enum Hydro {
    /// `sph_density` and `sph_force` (float(8, 16)) on the bit-exact emulator.
    Emulator(Box<Emulators>),
    /// float64 on the host.
    Native,
}

impl Hydro {
    /// The emulator with the shipped pipelines, or float64.
    pub fn new(emulated: bool, threads: usize) -> Result<Hydro, String> {
        if emulated {
            let e = Emulators::shipped(Evaluator::Fast { threads, block: 0 })
                .map_err(|e| e.to_string())?;
            Ok(Hydro::Emulator(Box::new(e)))
        } else {
            Ok(Hydro::Native)
        }
    }

    /// `sph16` or `f64`.
    pub fn name(&self) -> &'static str {
        match self {
            Hydro::Emulator(_) => "sph16",
            Hydro::Native => "f64",
        }
    }
}

/// Settings of the integration.
#[derive(Debug, Clone, PartialEq)]
pub struct GasConfig {
    /// Adiabatic index.
    pub gamma: f64,
    /// Neighbours within `2h` (sets `eta`).
    pub n_ngb: f64,
    /// Smallest smoothing length.
    pub h_min: f64,
    /// Largest smoothing length.
    pub h_max: f64,
    /// Courant factor.
    pub courant: f64,
    /// The neighbour algorithm.
    pub algorithm: Algorithm,
    /// Threads (0: all cores).
    pub threads: usize,
}

/// Derivatives of one evaluation.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Derivs {
    /// Accelerations (SPH and gravity).
    pub a: Vec<[f64; 3]>,
    /// `du/dt`.
    pub dudt: Vec<f64>,
    /// Densities of stage 1.
    pub rho: Vec<f64>,
    /// `div v` of stage 1.
    pub div_v: Vec<f64>,
    /// Sound speeds of the host step.
    pub c: Vec<f64>,
    /// Pair evaluations of the two stages together.
    pub pairs: u64,
}

/// A gas and how its forces are computed.
pub struct Gas {
    /// The particles at time `t` (`x`, `v`, `u` synchronised).
    pub p: Particles,
    /// Time.
    pub t: f64,
    /// The derivatives at `t` (of the predicted state [`Gas::eval`]).
    pub d: Derivs,
    /// The state the derivatives were computed on (`x` at `t`, `v` and `u` predicted).
    pub eval: Particles,
    /// Settings.
    pub cfg: GasConfig,
    sph: Sph,
    hydro: Hydro,
    gravity: Option<Gravity>,
    /// Steps taken.
    pub steps: usize,
    /// Pair evaluations so far.
    pub pairs: u64,
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

impl Gas {
    /// A gas of particles `p` (their `h` as given) with forces from `hydro` and, if
    /// given, self-gravity; evaluates the derivatives at `t = 0`.
    pub fn new(
        p: Particles,
        cfg: GasConfig,
        hydro: Hydro,
        gravity: Option<Gravity>,
    ) -> Result<Gas, String> {
        let sph = Sph::new(cfg.gamma, cfg.algorithm).map_err(|e| e.to_string())?;
        let mut g = Gas {
            p: p.clone(),
            t: 0.0,
            d: Derivs::default(),
            eval: p.clone(),
            cfg,
            sph,
            hydro,
            gravity,
            steps: 0,
            pairs: 0,
        };
        g.d = g.derivs(&g.p.clone(), false)?;
        Ok(g)
    }

    /// The hydro device's name.
    pub fn hydro_name(&self) -> &'static str {
        self.hydro.name()
    }

    /// The gravity's precision, if there is gravity.
    pub fn gravity_precision(&self) -> Option<Precision> {
        self.gravity.as_ref().map(Gravity::precision)
    }

    /// Derivatives of state `p`: SPH on this gas's device (float64 if `native`) plus
    /// gravity (float64 too if `native`).
    fn derivs(&mut self, p: &Particles, native: bool) -> Result<Derivs, String> {
        let mut dev = match (&self.hydro, native) {
            (Hydro::Emulator(e), false) => Device::Emulator(e),
            _ => Device::Native {
                threads: self.cfg.threads,
            },
        };
        let r = self.sph.step(&mut dev, p).map_err(|e| e.to_string())?;
        let mut d = Derivs {
            a: r.forces.a,
            dudt: r.forces.dudt,
            rho: r.density.rho.clone(),
            div_v: (0..p.len()).map(|k| r.density.div_v(k)).collect(),
            c: r.inputs.iter().map(|f| f.c).collect(),
            pairs: 2 * r.plan.pairs(),
        };
        if let Some(g) = &self.gravity {
            let f = if native && g.precision() != Precision::F64 {
                let exact = Gravity::new(Precision::F64, g.eps, g.xsize, 1.0)?;
                exact.forces(&p.x, &p.m)?
            } else {
                g.forces(&p.x, &p.m)?
            };
            for (a, ag) in d.a.iter_mut().zip(&f.a) {
                for k in 0..3 {
                    a[k] += ag[k];
                }
            }
        }
        Ok(d)
    }

    /// The step `dt` the Courant, acceleration and cooling conditions allow now.
    pub fn dt(&self) -> f64 {
        let c = self.cfg.courant;
        let mut dt = f64::INFINITY;
        for k in 0..self.p.len() {
            let h = self.p.h[k];
            let ck = self.d.c[k];
            let vsig = ck + 1.2 * (ck + 2.0 * h * self.d.div_v[k].abs());
            if vsig > 0.0 {
                dt = dt.min(c * h / vsig);
            }
            let a = dot(self.d.a[k], self.d.a[k]).sqrt();
            if a > 0.0 {
                dt = dt.min(c * (h / a).sqrt());
            }
            if self.d.dudt[k] < 0.0 && self.p.u[k] > 0.0 {
                dt = dt.min(c * self.p.u[k] / -self.d.dudt[k]);
            }
        }
        dt
    }

    /// One leapfrog step of at most `dt_max` (module text); returns the step taken.
    pub fn step(&mut self, dt_max: f64) -> Result<f64, String> {
        let dt = self.dt().min(dt_max);
        if !(dt.is_finite() && dt > 0.0) {
            return Err(format!(
                "time step {dt} at t = {}: the gas has stalled",
                self.t
            ));
        }
        let n = self.p.len();
        let eta = eta(self.cfg.n_ngb);
        let mut q = self.p.clone();
        for k in 0..n {
            for c in 0..3 {
                q.v[k][c] += 0.5 * dt * self.d.a[k][c];
                q.x[k][c] += dt * q.v[k][c];
            }
            q.u[k] = (q.u[k] + 0.5 * dt * self.d.dudt[k]).max(0.0);
            q.h[k] = (eta * (q.m[k] / self.d.rho[k]).cbrt()).clamp(self.cfg.h_min, self.cfg.h_max);
        }
        // The state at t + dt with v and u predicted from the old derivatives.
        let mut pred = q.clone();
        for k in 0..n {
            for c in 0..3 {
                pred.v[k][c] += 0.5 * dt * self.d.a[k][c];
            }
            pred.u[k] = (pred.u[k] + 0.5 * dt * self.d.dudt[k]).max(0.0);
        }
        let d = self.derivs(&pred, false)?;
        for k in 0..n {
            for c in 0..3 {
                q.v[k][c] += 0.5 * dt * d.a[k][c];
            }
            q.u[k] = (q.u[k] + 0.5 * dt * d.dudt[k]).max(0.0);
        }
        self.pairs += d.pairs;
        self.p = q;
        self.d = d;
        self.eval = pred;
        self.t += dt;
        self.steps += 1;
        Ok(dt)
    }

    /// Kinetic and thermal energy.
    pub fn kinetic_thermal(&self) -> (f64, f64) {
        let mut k = 0.0;
        let mut u = 0.0;
        for i in 0..self.p.len() {
            k += 0.5 * self.p.m[i] * dot(self.p.v[i], self.p.v[i]);
            u += self.p.m[i] * self.p.u[i];
        }
        (k, u)
    }

    /// The rate at which the arithmetic moves the total energy at the current state:
    /// `sum_i m_i (v_i . (a_i - a64_i) + du_i/dt - du64_i/dt)`, the derivatives of this
    /// gas's devices against float64 SPH and gravity of the same state ([`Gas::eval`],
    /// the module text). Zero for a float64 gas.
    pub fn power_error(&mut self) -> Result<f64, String> {
        let native = matches!(self.hydro, Hydro::Native)
            && self
                .gravity
                .as_ref()
                .is_none_or(|g| g.precision() == Precision::F64);
        if native {
            return Ok(0.0);
        }
        let p = self.eval.clone();
        let e = self.derivs(&p, true)?;
        let mut s = 0.0;
        for k in 0..p.len() {
            let da = [0, 1, 2].map(|c| self.d.a[k][c] - e.a[k][c]);
            s += p.m[k] * (dot(p.v[k], da) + self.d.dudt[k] - e.dudt[k]);
        }
        Ok(s)
    }
}
