//! The exact solution of the one-dimensional Riemann problem for an ideal gas.
//!
//! Two constant states meet at `x = 0` at `t = 0`. The solution is self-similar in
//! `s = x / t`: a left wave (shock or rarefaction), a contact discontinuity moving with
//! the star-region velocity `u*`, and a right wave. The star pressure `p*` solves
//! `f_L(p) + f_R(p) + (u_R - u_L) = 0`, where `f_K` is the Rankine-Hugoniot relation for
//! `p > p_K` (shock) and the isentropic relation for `p <= p_K` (rarefaction); the method
//! and the test values follow E. F. Toro, *Riemann Solvers and Numerical Methods for Fluid
//! Dynamics* (3rd ed., 2009), chapter 4. `f` is monotone and concave in `p`, so Newton's
//! iteration from the two-rarefaction estimate converges without safeguards beyond
//! keeping `p` positive.

use std::fmt;

/// One constant state of an ideal gas.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct State {
    /// Density.
    pub rho: f64,
    /// Velocity.
    pub u: f64,
    /// Pressure.
    pub p: f64,
}

impl State {
    /// The sound speed `sqrt(gamma p / rho)`.
    pub fn sound_speed(&self, gamma: f64) -> f64 {
        (gamma * self.p / self.rho).sqrt()
    }

    /// The specific internal energy `p / ((gamma - 1) rho)`.
    pub fn internal_energy(&self, gamma: f64) -> f64 {
        self.p / ((gamma - 1.0) * self.rho)
    }
}

/// Why a Riemann problem has no solution of the kind computed here.
#[derive(Debug, Clone, PartialEq)]
pub enum RiemannError {
    /// A density or pressure that is not positive and finite, or gamma <= 1.
    BadState(String),
    /// The two rarefactions would leave a vacuum between them (`u_R - u_L` too large).
    Vacuum,
}

impl fmt::Display for RiemannError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RiemannError::BadState(w) => write!(f, "bad Riemann state: {w}"),
            RiemannError::Vacuum => write!(
                f,
                "the initial states generate a vacuum (pressure positivity condition fails)"
            ),
        }
    }
}

impl std::error::Error for RiemannError {}

/// The solved Riemann problem: the star region and the two waves.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Riemann {
    /// Left state.
    pub left: State,
    /// Right state.
    pub right: State,
    /// Ratio of specific heats.
    pub gamma: f64,
    /// Pressure of the star region.
    pub p_star: f64,
    /// Velocity of the star region (the contact's speed).
    pub u_star: f64,
    /// Density of the star region left of the contact.
    pub rho_star_left: f64,
    /// Density of the star region right of the contact.
    pub rho_star_right: f64,
}

/// `f_K(p)` and its derivative for the state `k` (Toro eqs. 4.6, 4.7, 4.37).
fn wave_fn(p: f64, k: &State, gamma: f64) -> (f64, f64) {
    let c = k.sound_speed(gamma);
    if p > k.p {
        let a = 2.0 / ((gamma + 1.0) * k.rho);
        let b = (gamma - 1.0) / (gamma + 1.0) * k.p;
        let q = (a / (p + b)).sqrt();
        let f = (p - k.p) * q;
        let df = q * (1.0 - 0.5 * (p - k.p) / (b + p));
        (f, df)
    } else {
        let e = (gamma - 1.0) / (2.0 * gamma);
        let r = (p / k.p).powf(e);
        let f = 2.0 * c / (gamma - 1.0) * (r - 1.0);
        // d/dp: (1 / (rho_K c_K)) (p / p_K)^(-(gamma + 1) / (2 gamma)).
        let df = (p / k.p).powf(-(gamma + 1.0) / (2.0 * gamma)) / (k.rho * c);
        (f, df)
    }
}

impl Riemann {
    /// Solves the problem; `p*` to a relative change below 1e-14.
    pub fn solve(left: State, right: State, gamma: f64) -> Result<Riemann, RiemannError> {
        if !(gamma > 1.0 && gamma.is_finite()) {
            return Err(RiemannError::BadState(format!("gamma = {gamma}")));
        }
        for (side, s) in [("left", &left), ("right", &right)] {
            if !(s.rho > 0.0
                && s.rho.is_finite()
                && s.p > 0.0
                && s.p.is_finite()
                && s.u.is_finite())
            {
                return Err(RiemannError::BadState(format!("{side} state {s:?}")));
            }
        }
        let (cl, cr) = (left.sound_speed(gamma), right.sound_speed(gamma));
        let du = right.u - left.u;
        if 2.0 * (cl + cr) / (gamma - 1.0) <= du {
            return Err(RiemannError::Vacuum);
        }
        // The two-rarefaction approximation (Toro eq. 4.46) as the first guess.
        let e = (gamma - 1.0) / (2.0 * gamma);
        let num = cl + cr - 0.5 * (gamma - 1.0) * du;
        let den = cl / left.p.powf(e) + cr / right.p.powf(e);
        let mut p = (num / den).powf(1.0 / e).max(1e-12 * left.p.min(right.p));
        for _ in 0..100 {
            let (fl, dfl) = wave_fn(p, &left, gamma);
            let (fr, dfr) = wave_fn(p, &right, gamma);
            let next = (p - (fl + fr + du) / (dfl + dfr)).max(1e-14 * p);
            let change = 2.0 * (next - p).abs() / (next + p);
            p = next;
            if change < 1e-14 {
                break;
            }
        }
        let (fl, _) = wave_fn(p, &left, gamma);
        let (fr, _) = wave_fn(p, &right, gamma);
        let u_star = 0.5 * (left.u + right.u) + 0.5 * (fr - fl);
        let g = (gamma - 1.0) / (gamma + 1.0);
        let star_rho = |k: &State| {
            let ratio = p / k.p;
            if p > k.p {
                k.rho * (ratio + g) / (g * ratio + 1.0)
            } else {
                k.rho * ratio.powf(1.0 / gamma)
            }
        };
        Ok(Riemann {
            left,
            right,
            gamma,
            p_star: p,
            u_star,
            rho_star_left: star_rho(&left),
            rho_star_right: star_rho(&right),
        })
    }

    /// The state at `s = x / t` (x measured from the initial discontinuity).
    pub fn sample(&self, s: f64) -> State {
        let gamma = self.gamma;
        let g1 = (gamma - 1.0) / (gamma + 1.0);
        let (p, u) = (self.p_star, self.u_star);
        if s <= u {
            let k = self.left;
            let c = k.sound_speed(gamma);
            if p > k.p {
                // Left shock.
                let speed = k.u
                    - c * ((gamma + 1.0) / (2.0 * gamma) * p / k.p + (gamma - 1.0) / (2.0 * gamma))
                        .sqrt();
                if s < speed {
                    k
                } else {
                    State {
                        rho: self.rho_star_left,
                        u,
                        p,
                    }
                }
            } else {
                // Left rarefaction: head k.u - c, tail u* - c*.
                let c_star = c * (p / k.p).powf((gamma - 1.0) / (2.0 * gamma));
                if s < k.u - c {
                    k
                } else if s > u - c_star {
                    State {
                        rho: self.rho_star_left,
                        u,
                        p,
                    }
                } else {
                    let f = 2.0 / (gamma + 1.0) + g1 / c * (k.u - s);
                    let rho = k.rho * f.powf(2.0 / (gamma - 1.0));
                    let uu = 2.0 / (gamma + 1.0) * (c + 0.5 * (gamma - 1.0) * k.u + s);
                    let pp = k.p * f.powf(2.0 * gamma / (gamma - 1.0));
                    State { rho, u: uu, p: pp }
                }
            }
        } else {
            let k = self.right;
            let c = k.sound_speed(gamma);
            if p > k.p {
                let speed = k.u
                    + c * ((gamma + 1.0) / (2.0 * gamma) * p / k.p + (gamma - 1.0) / (2.0 * gamma))
                        .sqrt();
                if s > speed {
                    k
                } else {
                    State {
                        rho: self.rho_star_right,
                        u,
                        p,
                    }
                }
            } else {
                let c_star = c * (p / k.p).powf((gamma - 1.0) / (2.0 * gamma));
                if s > k.u + c {
                    k
                } else if s < u + c_star {
                    State {
                        rho: self.rho_star_right,
                        u,
                        p,
                    }
                } else {
                    let f = 2.0 / (gamma + 1.0) - g1 / c * (k.u - s);
                    let rho = k.rho * f.powf(2.0 / (gamma - 1.0));
                    let uu = 2.0 / (gamma + 1.0) * (-c + 0.5 * (gamma - 1.0) * k.u + s);
                    let pp = k.p * f.powf(2.0 * gamma / (gamma - 1.0));
                    State { rho, u: uu, p: pp }
                }
            }
        }
    }

    /// Sod's shock tube: density 1 / 0.125, pressure 1 / 0.1, at rest, gamma given.
    pub fn sod(gamma: f64) -> Riemann {
        Riemann::solve(
            State {
                rho: 1.0,
                u: 0.0,
                p: 1.0,
            },
            State {
                rho: 0.125,
                u: 0.0,
                p: 0.1,
            },
            gamma,
        )
        .expect("Sod's states are valid")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol * b.abs().max(1e-300)
    }

    /// Toro (2009), table 4.3: the exact star values of his tests 1-5 as printed; test 1 is
    /// Sod's problem. Each value is given with its printed decimals: ours must round to it
    /// (within half a unit of its last digit).
    #[test]
    fn star_region_matches_toro_table_4_3() {
        // (left (rho, u, p), right, [(p*, decimals), (u*, ..), (rho*L, ..), (rho*R, ..)])
        type Row = ((f64, f64, f64), (f64, f64, f64), [(f64, i32); 4]);
        let cases: [Row; 5] = [
            (
                (1.0, 0.0, 1.0),
                (0.125, 0.0, 0.1),
                [(0.30313, 5), (0.92745, 5), (0.42632, 5), (0.26557, 5)],
            ),
            (
                (1.0, -2.0, 0.4),
                (1.0, 2.0, 0.4),
                [(0.00189, 5), (0.0, 5), (0.02185, 5), (0.02185, 5)],
            ),
            (
                (1.0, 0.0, 1000.0),
                (1.0, 0.0, 0.01),
                [(460.894, 3), (19.5975, 4), (0.57506, 5), (5.99924, 5)],
            ),
            (
                (1.0, 0.0, 0.01),
                (1.0, 0.0, 100.0),
                [(46.0950, 4), (-6.19633, 5), (5.99242, 5), (0.57511, 5)],
            ),
            (
                (5.99924, 19.5975, 460.894),
                (5.99242, -6.19633, 46.0950),
                [(1691.64, 2), (8.68975, 5), (14.2823, 4), (31.0426, 4)],
            ),
        ];
        for (row, (l, r, want)) in cases.into_iter().enumerate() {
            let sol = Riemann::solve(
                State {
                    rho: l.0,
                    u: l.1,
                    p: l.2,
                },
                State {
                    rho: r.0,
                    u: r.1,
                    p: r.2,
                },
                1.4,
            )
            .unwrap();
            let got = [
                sol.p_star,
                sol.u_star,
                sol.rho_star_left,
                sol.rho_star_right,
            ];
            for (name, (g, (w, dec))) in ["p*", "u*", "rho*L", "rho*R"]
                .iter()
                .zip(got.iter().zip(want))
            {
                // Test 5 starts from test 3's and 4's printed (rounded, 6-digit) star states:
                // that input rounding moves its outputs by up to ~1e-5 relative.
                let input_rounding = if row == 4 { 1e-5 * w.abs() } else { 0.0 };
                let half_unit = 0.5 * 10f64.powi(-dec) * (1.0 + 1e-9) + input_rounding;
                assert!(
                    (g - w).abs() <= half_unit,
                    "{name}: {g} does not round to {w} ({l:?} {r:?})"
                );
            }
        }
    }

    /// The star pressure satisfies the jump conditions to rounding.
    #[test]
    fn star_pressure_solves_the_pressure_function() {
        let sol = Riemann::sod(1.4);
        let (fl, _) = wave_fn(sol.p_star, &sol.left, 1.4);
        let (fr, _) = wave_fn(sol.p_star, &sol.right, 1.4);
        assert!((fl + fr + sol.right.u - sol.left.u).abs() < 1e-13);
    }

    /// Across the left rarefaction the solution is continuous; the right shock satisfies
    /// the Rankine-Hugoniot mass flux condition.
    #[test]
    fn sampled_profile_is_consistent() {
        let sol = Riemann::sod(1.4);
        let g = 1.4;
        let cl = sol.left.sound_speed(g);
        let head = sol.sample(-cl - 1e-9);
        assert_eq!(head, sol.left);
        let c_star = cl * (sol.p_star / sol.left.p).powf((g - 1.0) / (2.0 * g));
        let tail = sol.sample(sol.u_star - c_star - 1e-9);
        assert!(close(tail.rho, sol.rho_star_left, 1e-6));
        assert!(close(tail.p, sol.p_star, 1e-6));
        // Right shock speed from mass conservation across it.
        let s_mass = (sol.rho_star_right * sol.u_star - sol.right.rho * sol.right.u)
            / (sol.rho_star_right - sol.right.rho);
        assert_eq!(sol.sample(s_mass - 1e-9).rho, sol.rho_star_right);
        assert_eq!(sol.sample(s_mass + 1e-9), sol.right);
        // Sod at t = 0.15: the shock near x = 0.263 (Toro's figure 4.7 axis).
        assert!(
            (s_mass * 0.15 - 0.2629).abs() < 1e-3,
            "shock at {}",
            s_mass * 0.15
        );
    }

    #[test]
    fn refuses_bad_states_and_vacuum() {
        let ok = State {
            rho: 1.0,
            u: 0.0,
            p: 1.0,
        };
        assert!(matches!(
            Riemann::solve(State { rho: -1.0, ..ok }, ok, 1.4),
            Err(RiemannError::BadState(_))
        ));
        assert!(matches!(
            Riemann::solve(ok, ok, 1.0),
            Err(RiemannError::BadState(_))
        ));
        assert_eq!(
            Riemann::solve(State { u: -10.0, ..ok }, State { u: 10.0, ..ok }, 1.4),
            Err(RiemannError::Vacuum)
        );
    }
}
