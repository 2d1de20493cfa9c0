//! The Plummer scene: direct N-body leapfrog of a Plummer sphere, energy error against time.
//!
//! Physics: an equilibrium star cluster (Hénon units: G = M = 1, E = -1/4, crossing time
//! `2 sqrt(2)`), integrated with the kick-drift-kick leapfrog at a fixed step. A correct
//! integrator with exact forces conserves energy to its truncation error `~dt^2`, bounded
//! and oscillating; force errors add a random walk. That random walk is what the scene
//! measures for each pipeline.
//!
//! The bound on the random walk, derived from the pipeline's own force error measured in
//! the same run: the energy changes each step by `dE = dt sum_i m_i v_i . da_i`, with
//! `da_i` the force error of particle i. With per-particle errors independent across
//! particles and (at worst) across steps, after `k` steps
//! `sigma_E(k) = dt sqrt(k) sqrt(sum_i m_i^2 |v_i|^2 |da_i|^2 / 3)`; the `1/3` is the share
//! of a random error along `v_i`. We measure `|da_i|` against float64 at t = 0 and use the
//! run's mean `|v_i|^2`. A bias common to all pairs (GRAPE-5's +0.25%) acts as a slightly
//! larger G: the dynamics stay conservative and the float64 energy diagnostic moves only by
//! `b |delta W|`, which we add.

use crate::gravity::{Forces, Gravity, Precision};
use crate::ics::{Particles, energies, plummer};

/// Settings of one run.
#[derive(Debug, Clone, PartialEq)]
pub struct PlummerConfig {
    /// Particles.
    pub n: usize,
    /// Softening length.
    pub eps: f64,
    /// Time step.
    pub dt: f64,
    /// End time.
    pub t_end: f64,
    /// The pipeline's range (separations must stay below half of it).
    pub xsize: f64,
    /// Energy diagnostics every this many steps.
    pub every: usize,
    /// Seed of the initial conditions.
    pub seed: u64,
    /// Threads (0: all).
    pub threads: usize,
}

impl Default for PlummerConfig {
    fn default() -> Self {
        PlummerConfig {
            n: 1024,
            eps: 1.0 / 16.0,
            dt: 1.0 / 64.0,
            t_end: 10.0 * CROSSING_TIME,
            xsize: 128.0,
            every: 16,
            seed: 2026,
            threads: 0,
        }
    }
}

/// The crossing time of a Plummer sphere in Hénon units, `2 sqrt(2)`.
pub const CROSSING_TIME: f64 = 2.0 * std::f64::consts::SQRT_2;

/// What one run measured.
#[derive(Debug, Clone, PartialEq)]
pub struct PlummerReport {
    /// The precision.
    pub precision: Precision,
    /// `(t, (E - E0)/|E0|)` at every diagnostic.
    pub energy_error: Vec<(f64, f64)>,
    /// The largest `|E - E0|/|E0|`.
    pub max_energy_error: f64,
    /// rms over particles of `|a - a_f64| / |a_f64|` at t = 0.
    pub force_rms: f64,
    /// Mean over particles of `(a - a_f64) . a_f64 / |a_f64|^2` at t = 0 (the bias).
    pub force_bias: f64,
    /// The random-walk bound's one sigma at the end (relative to |E0|), from `force_rms`.
    pub walk_sigma: f64,
    /// The bias term of the bound (relative to |E0|).
    pub bias_term: f64,
    /// Wall seconds per step (force evaluation and integration).
    pub seconds_per_step: f64,
    /// Steps taken.
    pub steps: usize,
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// `y += s * d` for every particle (the leapfrog's kicks and drift).
fn advance(y: &mut [[f64; 3]], d: &[[f64; 3]], s: f64) {
    for (y, d) in y.iter_mut().zip(d) {
        for k in 0..3 {
            y[k] += s * d[k];
        }
    }
}

/// Runs the scene on `precision`, calling `progress(step, steps)` as it goes.
pub fn run(
    cfg: &PlummerConfig,
    precision: Precision,
    mut progress: impl FnMut(usize, usize),
) -> Result<PlummerReport, String> {
    let mut p: Particles = plummer(cfg.n, 10.0, cfg.seed);
    let mmin = p.m.iter().copied().fold(f64::INFINITY, f64::min);
    let mut grav = Gravity::new(precision, cfg.eps, cfg.xsize, mmin)?;
    grav.threads = cfg.threads;
    let mut exact = Gravity::new(Precision::F64, cfg.eps, cfg.xsize, mmin)?;
    exact.threads = cfg.threads;

    // The pipeline's force error at t = 0, against float64.
    let f0 = grav.forces(&p.x, &p.m)?;
    let e0f = exact.forces(&p.x, &p.m)?;
    let (mut s2, mut sb, mut da2) = (0.0, 0.0, Vec::with_capacity(cfg.n));
    for (a, b) in f0.a.iter().zip(&e0f.a) {
        let d = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
        let bb = dot(*b, *b);
        s2 += dot(d, d) / bb;
        sb += dot(d, *b) / bb;
        da2.push(dot(d, d));
    }
    let force_rms = (s2 / cfg.n as f64).sqrt();
    let force_bias = sb / cfg.n as f64;

    let (k0, w0) = energies(&p, cfg.eps);
    let e0 = k0 + w0;
    let steps = (cfg.t_end / cfg.dt).round() as usize;
    let mut f: Forces = f0;
    let mut energy_error = vec![(0.0, 0.0)];
    let mut v2_sum = 0.0;
    let mut v2_count = 0usize;
    let mut w_min = w0;
    let mut w_max = w0;
    let start = std::time::Instant::now();
    for step in 1..=steps {
        advance(&mut p.v, &f.a, 0.5 * cfg.dt);
        advance(&mut p.x, &p.v, cfg.dt);
        f = grav.forces(&p.x, &p.m)?;
        advance(&mut p.v, &f.a, 0.5 * cfg.dt);
        if step % cfg.every == 0 || step == steps {
            let (k, w) = energies(&p, cfg.eps);
            energy_error.push((step as f64 * cfg.dt, (k + w - e0) / e0.abs()));
            w_min = w_min.min(w);
            w_max = w_max.max(w);
            v2_sum += p.v.iter().map(|v| dot(*v, *v)).sum::<f64>() / cfg.n as f64;
            v2_count += 1;
        }
        progress(step, steps);
    }
    let seconds_per_step = start.elapsed().as_secs_f64() / steps.max(1) as f64;
    let mean_v2 = v2_sum / v2_count.max(1) as f64;
    // sum_i m_i^2 v_i^2 |da_i|^2 / 3 with v_i^2 replaced by its mean.
    let per_step: f64 =
        p.m.iter()
            .zip(&da2)
            .map(|(m, d)| m * m * mean_v2 * d / 3.0)
            .sum::<f64>()
            .sqrt();
    let walk_sigma = cfg.dt * (steps as f64).sqrt() * per_step / e0.abs();
    let bias_term = force_bias.abs() * (w_max - w_min) / e0.abs();
    let max_energy_error = energy_error.iter().map(|e| e.1.abs()).fold(0.0, f64::max);
    Ok(PlummerReport {
        precision,
        energy_error,
        max_energy_error,
        force_rms,
        force_bias,
        walk_sigma,
        bias_term,
        seconds_per_step,
        steps,
    })
}
