//! The host's step between the two SPH stages (`sph_density`, then `sph_force`), written
//! once for everything that chains them: the runtime's SPH API (`progrape::sph`), the
//! end-to-end tests, `progrape-ctl bench` and pgr's own accuracy tests (which cannot
//! depend on the runtime).
//!
//! From stage 1's sums of particle i (`rho`, `rho div v`, `rho curl v`, as the pipeline
//! returns them) and its internal energy `u` and smoothing length `h`, with the ideal-gas
//! equation of state `P = (gamma - 1) rho u`:
//!
//! * `pr = P / rho^2` (the pressure term of eqs. 8 and 9),
//! * `c = sqrt(gamma P / rho) = sqrt(gamma (gamma - 1) u)`, the sound speed,
//! * the switch of eq. 12, `f = |div v| / (|div v| + |curl v| + 1e-4 c / h)` with
//!   `div v = (rho div v) / rho`, `|curl v| = |rho curl v| / rho`.
//!
//! Cold static gas (`div v = curl v = 0` and `c = 0`, i.e. `u = 0`) makes the printed
//! switch `0 / 0`. Here it is **`f = 0`**: the numerator is never larger than the
//! denominator and both are sums of non-negative terms, so whenever the denominator is 0
//! the numerator is 0 too, and `f = 0` is the switch's value along every approach with
//! `div v = 0` (no compression, no viscosity). The step never returns NaN for inputs that
//! satisfy [`check_inputs`]: `rho > 0` and finite, `u >= 0` and finite, `h > 0` and
//! finite, the stage-1 sums finite.
//!
//! [`ForceInputs`] hold the physical `c` and `f`; the artificial viscosity's alpha and
//! beta reach `sph_force` folded into them ([`Viscosity::pipeline`]).

/// The floor of the switch of eq. 12: `1e-4 c / h` in its denominator.
pub const SWITCH_FLOOR: f64 = 1e-4;

/// The artificial viscosity's parameters of eq. 10, `Pi_ij = f_ij (-alpha c_ij mu_ij +
/// beta mu_ij^2) / rho_ij`: by default the seed's alpha = 1, beta = 2.
///
/// `sph_force.pgdl` takes them through its inputs `c` and `f`: the host sends
/// `c' = (alpha / beta) c` and `f' = beta f` ([`Viscosity::pipeline`]) and the pipeline
/// computes `Pi_ij = f'_ij (mu_ij^2 - c'_ij mu_ij) / rho_ij`, which is eq. 10 (`c` and `f`
/// appear nowhere else). At the default the two scalings are by powers of two, which
/// commute with every rounding of the pipeline (exponent range aside): the same bits as
/// the pipeline with the constant products `1 * c mu` and `2 * mu^2`. No viscosity is
/// `alpha = beta = 0` (`f' = c' = 0`); `beta = 0` with `alpha > 0` cannot be expressed
/// this way and is refused, as are negative, NaN and infinite values.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Viscosity {
    alpha: f64,
    beta: f64,
}

impl Default for Viscosity {
    /// The seed's alpha = 1, beta = 2.
    fn default() -> Self {
        Viscosity {
            alpha: 1.0,
            beta: 2.0,
        }
    }
}

/// Why [`Viscosity::new`] refuses a pair of parameters.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("artificial viscosity alpha = {alpha}, beta = {beta}: {reason}")]
pub struct BadViscosity {
    /// The alpha given.
    pub alpha: f64,
    /// The beta given.
    pub beta: f64,
    /// What is wrong.
    pub reason: &'static str,
}

impl Viscosity {
    /// alpha and beta of eq. 10: each finite and at least 0, and beta > 0 unless both
    /// are 0 (the pipeline carries alpha as `alpha / beta`; see the type's text).
    pub fn new(alpha: f64, beta: f64) -> Result<Viscosity, BadViscosity> {
        let bad = |reason| {
            Err(BadViscosity {
                alpha,
                beta,
                reason,
            })
        };
        if !(alpha.is_finite() && beta.is_finite()) {
            return bad("both must be finite numbers");
        }
        if alpha < 0.0 || beta < 0.0 {
            return bad("both must be at least 0");
        }
        if beta == 0.0 && alpha > 0.0 {
            return bad(
                "beta = 0 with alpha > 0 cannot be expressed: sph_force takes alpha as                  alpha / beta; give beta > 0 (or alpha = beta = 0 for no viscosity)",
            );
        }
        Ok(Viscosity { alpha, beta })
    }

    /// alpha (the term linear in `mu`).
    pub fn alpha(&self) -> f64 {
        self.alpha
    }

    /// beta (the term in `mu^2`).
    pub fn beta(&self) -> f64 {
        self.beta
    }

    /// The inputs `(c', f')` that `sph_force.pgdl` takes for a particle with sound speed
    /// `c` and switch `f`: `((alpha / beta) c, beta f)`, `(0, 0)` without viscosity.
    #[inline]
    pub fn pipeline(&self, c: f64, f: f64) -> (f64, f64) {
        if self.beta == 0.0 {
            (0.0, 0.0)
        } else {
            (c * (self.alpha / self.beta), f * self.beta)
        }
    }
}

/// Stage 2's per-particle inputs besides x, v, m and h (the host names of
/// `sph_force.pgdl`: `rho`, `pr`, `c`, `f`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForceInputs {
    /// Density.
    pub rho: f64,
    /// `P / rho^2`.
    pub pr: f64,
    /// Sound speed.
    pub c: f64,
    /// The viscosity switch of eq. 12, in `[0, 1]`.
    pub f: f64,
}

/// Why [`check_inputs`] refuses a particle's inputs to the host step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HostStepFault {
    /// The density is not positive and finite.
    Density,
    /// The internal energy is negative or not finite.
    Energy,
    /// The smoothing length is not positive and finite.
    SmoothingLength,
    /// `rho div v` or a component of `rho curl v` is not finite.
    Velocity,
    /// gamma is not finite or not above 1.
    Gamma,
}

impl std::fmt::Display for HostStepFault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            HostStepFault::Density => "density not positive and finite",
            HostStepFault::Energy => "internal energy negative or not finite",
            HostStepFault::SmoothingLength => "smoothing length not positive and finite",
            HostStepFault::Velocity => "div v or curl v not finite",
            HostStepFault::Gamma => "gamma not finite and above 1",
        })
    }
}

/// Checks the preconditions of [`force_inputs`] (see the module text).
#[inline]
pub fn check_inputs(
    gamma: f64,
    rho: f64,
    rho_divv: f64,
    rho_curl: [f64; 3],
    u: f64,
    h: f64,
) -> Result<(), HostStepFault> {
    if !(gamma.is_finite() && gamma > 1.0) {
        return Err(HostStepFault::Gamma);
    }
    if !(rho.is_finite() && rho > 0.0) {
        return Err(HostStepFault::Density);
    }
    if !(u.is_finite() && u >= 0.0) {
        return Err(HostStepFault::Energy);
    }
    if !(h.is_finite() && h > 0.0) {
        return Err(HostStepFault::SmoothingLength);
    }
    if !(rho_divv.is_finite() && rho_curl.iter().all(|c| c.is_finite())) {
        return Err(HostStepFault::Velocity);
    }
    Ok(())
}

/// The host step for one particle (see the module text): the ideal-gas pressure term,
/// the sound speed and the switch of eq. 12, with `f = 0` for cold static gas.
#[inline]
pub fn force_inputs(
    gamma: f64,
    rho: f64,
    rho_divv: f64,
    rho_curl: [f64; 3],
    u: f64,
    h: f64,
) -> ForceInputs {
    let p = (gamma - 1.0) * rho * u;
    let c = (gamma * p / rho).sqrt();
    let div = (rho_divv / rho).abs();
    let curl = (rho_curl[0] * rho_curl[0] + rho_curl[1] * rho_curl[1] + rho_curl[2] * rho_curl[2])
        .sqrt()
        / rho;
    let den = div + curl + SWITCH_FLOOR * c / h;
    // den == 0 only when div == 0: the limit along div v = 0 (module text).
    let f = if den > 0.0 { div / den } else { 0.0 };
    ForceInputs {
        rho,
        pr: p / (rho * rho),
        c,
        f,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cold_static_gas_has_a_zero_switch_and_no_nan() {
        let s = force_inputs(5.0 / 3.0, 1.0, 0.0, [0.0; 3], 0.0, 0.1);
        assert_eq!(
            s,
            ForceInputs {
                rho: 1.0,
                pr: 0.0,
                c: 0.0,
                f: 0.0
            }
        );
        // Warm static gas: the floor makes f = 0 too, from a non-zero denominator.
        let s = force_inputs(5.0 / 3.0, 2.0, 0.0, [0.0; 3], 1.5, 0.1);
        assert_eq!(s.f, 0.0);
        assert_eq!(s.pr, (2.0 / 3.0) * 2.0 * 1.5 / 4.0);
        assert!((s.c - (5.0f64 / 3.0 * 2.0 / 3.0 * 1.5).sqrt()).abs() < 1e-15);
    }

    #[test]
    fn pure_compression_of_cold_gas_switches_fully_on() {
        // div v != 0, curl v = 0, c = 0: f = 1.
        let s = force_inputs(1.4, 1.0, -3.0, [0.0; 3], 0.0, 0.1);
        assert_eq!(s.f, 1.0);
        // Pure shear: f = 0; equal parts: 1/2 up to the floor.
        let s = force_inputs(1.4, 1.0, 0.0, [0.0, 2.0, 0.0], 1.0, 0.1);
        assert_eq!(s.f, 0.0);
        let s = force_inputs(1.4, 2.0, 4.0, [0.0, 0.0, -4.0], 0.0, 0.1);
        assert_eq!(s.f, 0.5);
    }

    #[test]
    fn viscosity_parameters_and_their_pipeline_inputs() {
        let d = Viscosity::default();
        assert_eq!((d.alpha(), d.beta()), (1.0, 2.0));
        // Powers of two at the default: exact.
        assert_eq!(d.pipeline(0.75, 0.3), (0.375, 0.6));
        let v = Viscosity::new(0.5, 1.0).unwrap();
        assert_eq!(v.pipeline(2.0, 0.25), (1.0, 0.25));
        // No viscosity, and no linear term.
        assert_eq!(
            Viscosity::new(0.0, 0.0).unwrap().pipeline(3.0, 0.5),
            (0.0, 0.0)
        );
        assert_eq!(
            Viscosity::new(0.0, 1.5).unwrap().pipeline(3.0, 0.5),
            (0.0, 0.75)
        );
        for (a, b, word) in [
            (1.0, 0.0, "beta = 0 with alpha > 0"),
            (-1.0, 2.0, "at least 0"),
            (1.0, -0.5, "at least 0"),
            (f64::NAN, 2.0, "finite"),
            (1.0, f64::INFINITY, "finite"),
        ] {
            let e = Viscosity::new(a, b).unwrap_err();
            let msg = e.to_string();
            assert!(
                msg.contains("alpha") && msg.contains("beta") && msg.contains(word),
                "{msg}"
            );
        }
    }

    #[test]
    fn bad_inputs_are_named() {
        let ok = check_inputs(1.4, 1.0, 0.0, [0.0; 3], 0.0, 0.1);
        assert_eq!(ok, Ok(()));
        let f = |g, r, d, u, h| check_inputs(g, r, d, [0.0; 3], u, h).unwrap_err();
        assert_eq!(f(1.4, 0.0, 0.0, 1.0, 0.1), HostStepFault::Density);
        assert_eq!(f(1.4, -1.0, 0.0, 1.0, 0.1), HostStepFault::Density);
        assert_eq!(f(1.4, f64::NAN, 0.0, 1.0, 0.1), HostStepFault::Density);
        assert_eq!(f(1.4, 1.0, 0.0, -1e-9, 0.1), HostStepFault::Energy);
        assert_eq!(f(1.4, 1.0, 0.0, f64::INFINITY, 0.1), HostStepFault::Energy);
        assert_eq!(f(1.4, 1.0, 0.0, 1.0, 0.0), HostStepFault::SmoothingLength);
        assert_eq!(f(1.4, 1.0, f64::NAN, 1.0, 0.1), HostStepFault::Velocity);
        assert_eq!(f(1.0, 1.0, 0.0, 1.0, 0.1), HostStepFault::Gamma);
    }
}
