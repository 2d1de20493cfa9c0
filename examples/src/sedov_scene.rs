//! The Sedov scene: a point blast in a uniform cold gas in 3D SPH, the shock radius against
//! time beside the Sedov-Taylor solution `R = xi0 (E t^2 / rho0)^(1/5)` ([`crate::sedov`]).
//!
//! Set-up: a cubic lattice of `n_side^3` equal masses filling `[-1/2, 1/2]^3` (rho0 = 1),
//! gamma = 5/3, cold (`u0 = 1e-6`: the sound speed 1.5e-3 makes the shock's Mach number
//! above 500 while it is inside the box, the strong-shock limit the solution assumes), and
//! `E = 1` of thermal energy given to the particles within `2 h0` of the centre, weighted
//! by the kernel `W(r, h0)` (the few tens of particles of one kernel: a point as the
//! particles resolve one, without the single-particle spike that a one-particle injection
//! makes at the lattice's scale). The lattice is free at its faces; the cold gas does not
//! move there within the run.
//!
//! Measuring the shock radius: the particles' SPH densities, averaged in radial shells of
//! half a lattice spacing, and the radius of the largest shell mean (refined by a parabola
//! through it and its two neighbours). The density peak because in the similarity solution
//! the density is largest exactly at the shock (4 rho0 for gamma = 5/3, falling steeply
//! inward), so the peak marks the front; the density is what stage 1 computes directly (a
//! kernel sum, smooth), while the velocity and pressure peaks carry the viscosity's and the
//! time integration's noise; and the cold background has no density structure of its own
//! to confuse a peak with. The SPH front is spread over about `2 h` and its peak sits a
//! little behind the true front.
//!
//! The run stops when the analytic front reaches `r_end` (default 0.35: the shock stays
//! more than `2 h0` inside the box), with shock radii measured at `samples` times equally
//! spaced in `t^(2/5)` (equally spaced in the expected radius) from the time the analytic
//! front is at three injection radii.

use progrape::sph::{Algorithm, Particles};

use crate::gas::{COURANT, Gas, GasConfig, Hydro, eta};
use crate::ics::lattice;
use crate::sedov::xi0;

/// Settings of one run.
#[derive(Debug, Clone, PartialEq)]
pub struct SedovConfig {
    /// Lattice points per side.
    pub n_side: usize,
    /// Neighbours within `2h`.
    pub n_ngb: f64,
    /// The analytic shock radius at which the run ends.
    pub r_end: f64,
    /// Shock radius measurements.
    pub samples: usize,
    /// Threads (0: all).
    pub threads: usize,
}

impl Default for SedovConfig {
    fn default() -> Self {
        SedovConfig {
            n_side: 20,
            n_ngb: 50.0,
            r_end: 0.35,
            samples: 10,
            threads: 0,
        }
    }
}

/// The adiabatic index.
pub const GAMMA: f64 = 5.0 / 3.0;
/// The background's internal energy.
pub const U0: f64 = 1e-6;

/// What one run measured.
#[derive(Debug, Clone, PartialEq)]
pub struct SedovReport {
    /// `sph16` or `f64`.
    pub hydro: &'static str,
    /// Particles.
    pub n: usize,
    /// The blast energy `E` (kinetic plus thermal above the background, at t = 0).
    pub energy: f64,
    /// `(t, measured R, analytic R, analytic R as the measurement sees it)` per sample
    /// ([`smoothed_front`]).
    pub radius: Vec<(f64, f64, f64, f64)>,
    /// `(t, (E - E0) / E0)` per sample.
    pub energy_error: Vec<(f64, f64)>,
    /// Largest `|R - R_analytic| / R_analytic` over the samples.
    pub max_radius_error: f64,
    /// Largest `|R - R_seen| / R_seen` over the samples, `R_seen` the analytic front
    /// through the measurement ([`smoothed_front`]).
    pub max_seen_error: f64,
    /// The width of the measurement's Gaussian (half a lattice spacing).
    pub sigma: f64,
    /// The smoothing length of the background.
    pub h0: f64,
    /// `(r, rho)` of every particle at the end.
    pub profile: Vec<(f64, f64)>,
    /// Steps taken.
    pub steps: usize,
    /// Pair evaluations per step (both stages), averaged.
    pub pairs_per_step: f64,
    /// Wall seconds per step.
    pub seconds_per_step: f64,
}

/// The cubic spline of the pipelines, `W(r, h) = w(q) / (pi h^3)`, `q = r / h < 2`
/// (`w` of [`progrape::reference::spline_w`]).
pub fn kernel(r: f64, h: f64) -> f64 {
    let q = r / h;
    progrape::reference::spline_w(q * q) / (std::f64::consts::PI * h * h * h)
}

fn norm(x: [f64; 3]) -> f64 {
    (x[0] * x[0] + x[1] * x[1] + x[2] * x[2]).sqrt()
}

/// The initial particles (module text) and the background's smoothing length.
pub fn initial(cfg: &SedovConfig) -> (Particles, f64) {
    let n_side = cfg.n_side;
    let dx = 1.0 / n_side as f64;
    let x = lattice(n_side, n_side, n_side, dx, [-0.5; 3]);
    let n = x.len();
    let m = 1.0 / n as f64;
    let h0 = eta(cfg.n_ngb) * dx;
    let w: Vec<f64> = x.iter().map(|p| kernel(norm(*p), h0)).collect();
    let wsum: f64 = w.iter().sum();
    let u: Vec<f64> = w.iter().map(|w| U0 + w / (wsum * m)).collect();
    (
        Particles {
            v: vec![[0.0; 3]; n],
            m: vec![m; n],
            u,
            h: vec![h0; n],
            x,
        },
        h0,
    )
}

/// The radius of the density peak (module text) of particles of masses `m` at radii `r`:
/// the shell-averaged density smoothed by a Gaussian of width `sigma` in r,
/// `rho(r) = sum_i m_i K(r - r_i) / (4 pi r^2)`, `K` the unit Gaussian, evaluated every
/// `sigma / 8` from `2 sigma` to `r_max`, and the radius of its largest value. Counting
/// mass per shell volume (not averaging the particles' own densities) keeps the
/// near-empty hot interior at its low density, and the Gaussian averages over the
/// lattice's shells of equal radius, which fixed bins would cut through.
pub fn peak_radius(r: &[f64], m: &[f64], sigma: f64, r_max: f64) -> f64 {
    let mut best = (f64::NEG_INFINITY, 0.0);
    let norm = 1.0 / ((2.0 * std::f64::consts::PI).sqrt() * sigma * 4.0 * std::f64::consts::PI);
    let steps = ((r_max - 2.0 * sigma) / (sigma / 8.0)).ceil() as usize;
    for k in 0..=steps {
        let x = 2.0 * sigma + k as f64 * sigma / 8.0;
        let mut s = 0.0;
        for (&ri, &mi) in r.iter().zip(m) {
            let z = (ri - x) / sigma;
            if z.abs() < 5.0 {
                s += mi * (-0.5 * z * z).exp();
            }
        }
        let rho = s * norm / (x * x);
        if rho > best.0 {
            best = (rho, x);
        }
    }
    best.1
}

/// The analytic front as [`peak_radius`] sees it: the peak of the similarity solution's
/// density (shock at `r_shock`, background 1 outside), shell-averaged and smoothed by the
/// same Gaussian of width `sigma`. The smoothing moves the peak of the steep post-shock
/// profile inward by a fraction of `sigma`; this is the radius the measurement of an
/// exact solution would give, no parameter fitted.
pub fn smoothed_front(gamma: f64, r_shock: f64, sigma: f64) -> f64 {
    let (sim, _) = crate::sedov::profile(gamma, 1e-2, 4000);
    // rho(r) on a fine grid by linear interpolation of G(lambda) (lambda decreasing).
    let rho = |r: f64| -> f64 {
        let l = r / r_shock;
        if l >= 1.0 {
            return 1.0;
        }
        let k = sim.partition_point(|p| p.lambda > l);
        if k == 0 {
            return sim[0].g;
        }
        if k >= sim.len() {
            return 0.0;
        }
        let (a, b) = (sim[k - 1], sim[k]);
        let f = (l - b.lambda) / (a.lambda - b.lambda);
        b.g + f * (a.g - b.g)
    };
    let dr = sigma / 200.0;
    let r_max = r_shock + 6.0 * sigma;
    let cells: Vec<(f64, f64)> = (0..(r_max / dr) as usize)
        .map(|k| {
            let r = (k as f64 + 0.5) * dr;
            (r, rho(r) * r * r * dr)
        })
        .collect();
    let mut best = (f64::NEG_INFINITY, 0.0);
    let steps = 1600;
    for k in 0..=steps {
        let x = r_shock - 4.0 * sigma + 6.0 * sigma * k as f64 / steps as f64;
        if x <= 0.0 {
            continue;
        }
        let s: f64 = cells
            .iter()
            .map(|&(r, w)| w * (-0.5 * ((r - x) / sigma).powi(2)).exp())
            .sum();
        let v = s / (x * x);
        if v > best.0 {
            best = (v, x);
        }
    }
    best.1
}

/// Runs the blast on `hydro`, calling `progress(t, t_end)` after every step.
pub fn run(
    cfg: &SedovConfig,
    hydro: Hydro,
    mut progress: impl FnMut(f64, f64),
) -> Result<SedovReport, String> {
    let (p, h0) = initial(cfg);
    let n = p.len();
    let dx = 1.0 / cfg.n_side as f64;
    let gas_cfg = GasConfig {
        gamma: GAMMA,
        n_ngb: cfg.n_ngb,
        h_min: h0 / 8.0,
        h_max: 1.5 * h0,
        courant: COURANT,
        algorithm: Algorithm::B { n_group: 16 },
        threads: cfg.threads,
    };
    let mut gas = Gas::new(p, gas_cfg, hydro, None)?;
    let (k0, u0) = gas.kinetic_thermal();
    let background = U0 * gas.p.m.iter().sum::<f64>();
    let e0 = k0 + u0 - background;
    let xi = xi0(GAMMA);
    let radius_at = |t: f64| xi * (e0 * t * t).powf(0.2);
    let time_at = |r: f64| (r / xi).powf(2.5) / e0.sqrt();
    // The injection's mass-weighted radius (of the energy).
    let r_inj = {
        let (mut s, mut w) = (0.0, 0.0);
        for k in 0..n {
            let e = gas.p.m[k] * (gas.p.u[k] - U0);
            s += e * norm(gas.p.x[k]);
            w += e;
        }
        s / w
    };
    let t_end = time_at(cfg.r_end);
    let t_first = time_at((3.0 * r_inj).min(cfg.r_end));
    let samples = cfg.samples.max(1);
    let times: Vec<f64> = (0..samples)
        .map(|s| {
            let f = if samples == 1 {
                1.0
            } else {
                s as f64 / (samples - 1) as f64
            };
            let a = t_first.powf(0.4);
            let b = t_end.powf(0.4);
            (a + f * (b - a)).powf(2.5)
        })
        .collect();
    let mut radius = Vec::new();
    let mut energy_error = Vec::new();
    let start = std::time::Instant::now();
    let mut next = 0;
    let mut profile = Vec::new();
    while next < times.len() {
        gas.step(times[next] - gas.t)?;
        progress(gas.t, t_end);
        if gas.t >= times[next] * (1.0 - 1e-12) {
            profile = (0..n)
                .map(|k| (norm(gas.p.x[k]), gas.d.rho[k]))
                .collect::<Vec<_>>();
            let radii: Vec<f64> = gas.p.x.iter().map(|x| norm(*x)).collect();
            let r = peak_radius(&radii, &gas.p.m, 0.5 * dx, 0.5);
            let ra = radius_at(gas.t);
            radius.push((gas.t, r, ra, smoothed_front(GAMMA, ra, 0.5 * dx)));
            let (k, u) = gas.kinetic_thermal();
            energy_error.push((gas.t, (k + u - background - e0) / e0));
            next += 1;
        }
    }
    let seconds_per_step = start.elapsed().as_secs_f64() / gas.steps.max(1) as f64;
    let max_radius_error = radius
        .iter()
        .map(|&(_, r, a, _)| ((r - a) / a).abs())
        .fold(0.0, f64::max);
    let max_seen_error = radius
        .iter()
        .map(|&(_, r, _, a)| ((r - a) / a).abs())
        .fold(0.0, f64::max);
    Ok(SedovReport {
        hydro: gas.hydro_name(),
        n,
        energy: e0,
        radius,
        energy_error,
        max_radius_error,
        max_seen_error,
        sigma: 0.5 * dx,
        h0,
        profile,
        steps: gas.steps,
        pairs_per_step: gas.pairs as f64 / gas.steps.max(1) as f64,
        seconds_per_step,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The kernel integrates to 1 (midpoint rule over the sphere of radius 2h).
    #[test]
    fn kernel_is_normalised() {
        let h = 0.3;
        let steps = 20_000;
        let dr = 2.0 * h / steps as f64;
        let s: f64 = (0..steps)
            .map(|k| {
                let r = (k as f64 + 0.5) * dr;
                4.0 * std::f64::consts::PI * r * r * kernel(r, h) * dr
            })
            .sum();
        assert!((s - 1.0).abs() < 1e-6, "{s}");
    }

    /// The injection gives exactly E = 1 above the background.
    #[test]
    fn injection_energy_is_one() {
        let cfg = SedovConfig {
            n_side: 8,
            ..SedovConfig::default()
        };
        let (p, _) = initial(&cfg);
        let e: f64 = p.m.iter().zip(&p.u).map(|(m, u)| m * (u - U0)).sum();
        assert!((e - 1.0).abs() < 1e-12, "{e}");
    }

    /// The peak finder finds a thin shell of particles at r = 0.237 (a Gaussian
    /// smoothing of a delta shell peaks at the shell, less the `1/r^2`'s shift of about
    /// `2 sigma^2 / r`).
    #[test]
    fn peak_of_a_shell() {
        let r: Vec<f64> = (0..1000).map(|k| 0.237 + 1e-4 * (k % 3) as f64).collect();
        let m = vec![1e-3; 1000];
        let sigma = 0.02;
        let p = peak_radius(&r, &m, sigma, 0.5);
        let expect = 0.2371 - 2.0 * sigma * sigma / 0.237;
        assert!((p - expect).abs() < sigma / 8.0, "{p} against {expect}");
    }
}
