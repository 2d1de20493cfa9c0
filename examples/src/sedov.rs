//! The Sedov-Taylor point blast in three dimensions.
//!
//! An energy `E` released at a point in a cold gas of density `rho0` drives a strong shock
//! whose radius grows as `R(t) = xi0 (E t^2 / rho0)^(1/5)`. The constant `xi0` depends only
//! on gamma; it is computed here from the similarity solution, not typed in.
//!
//! With `lambda = r / R`, `alpha = 2/5` (so `R ~ t^alpha`) and the similarity forms
//! `v = alpha (r/t) V(lambda)`, `rho = rho0 G(lambda)`, `p = rho0 (alpha r/t)^2 P(lambda)`,
//! the Euler equations of a spherically symmetric ideal gas become three ordinary
//! differential equations in `x = ln lambda` (derived from continuity, momentum and the
//! constancy of `p rho^-gamma` along a particle path):
//!
//! ```text
//! (V-1) G' + G V'                      = -3 G V
//! (V-1) V' + P'/G                      = -V^2 + V/alpha - 2 P/G
//! alpha (V-1) (P'/P - gamma G'/G)      = 2 - 2 alpha V
//! ```
//!
//! Behind a strong shock the Rankine-Hugoniot conditions give `V(1) = 2/(gamma+1)`,
//! `G(1) = (gamma+1)/(gamma-1)`, `P(1) = 2/(gamma+1)`. The system is integrated inward
//! (fourth-order Runge-Kutta in `x`) and the energy inside the shock,
//! `E = (16 pi / 25) (rho0 R^5 / t^2) I` with
//! `I = int_0^1 (G V^2 / 2 + P / (gamma - 1)) lambda^4 d lambda`, fixes
//! `xi0 = ((16 pi / 25) I)^(-1/5)`. (The equations are those of L. I. Sedov, *Similarity and
//! Dimensional Methods in Mechanics*, 1959, in our own variables.)

/// The similarity functions at one `lambda`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Profile {
    /// `r / R`.
    pub lambda: f64,
    /// Velocity `v / (alpha r / t)`.
    pub v: f64,
    /// Density `rho / rho0`.
    pub g: f64,
    /// Pressure `p / (rho0 (alpha r / t)^2)`.
    pub p: f64,
}

const ALPHA: f64 = 0.4;

/// `d(G, V, P)/d ln lambda`.
fn derivs(gamma: f64, y: [f64; 3]) -> [f64; 3] {
    let [g, v, p] = y;
    let w = v - 1.0;
    // Rows: unknowns (G', V', P').
    let a = [
        [w, g, 0.0],
        [0.0, w, 1.0 / g],
        [-ALPHA * gamma * w / g, 0.0, ALPHA * w / p],
    ];
    let b = [
        -3.0 * g * v,
        -v * v + v / ALPHA - 2.0 * p / g,
        2.0 - 2.0 * ALPHA * v,
    ];
    solve3(a, b)
}

/// Gaussian elimination with partial pivoting of a 3x3 system.
fn solve3(mut a: [[f64; 3]; 3], mut b: [f64; 3]) -> [f64; 3] {
    for col in 0..3 {
        let piv = (col..3)
            .max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))
            .unwrap_or(col);
        a.swap(col, piv);
        b.swap(col, piv);
        for row in col + 1..3 {
            let f = a[row][col] / a[col][col];
            let pivot_row = a[col];
            for (x, p) in a[row].iter_mut().zip(pivot_row).skip(col) {
                *x -= f * p;
            }
            b[row] -= f * b[col];
        }
    }
    let mut x = [0.0; 3];
    for row in (0..3).rev() {
        let s: f64 = (row + 1..3).map(|k| a[row][k] * x[k]).sum();
        x[row] = (b[row] - s) / a[row][row];
    }
    x
}

/// The similarity solution from the shock (`lambda = 1`) inward to `lambda_min`, with
/// `steps` Runge-Kutta steps, and the energy integral `I` (integrated as a fourth
/// component of the same Runge-Kutta system, plus the analytic tail below `lambda_min`,
/// where `G` is negligible and `P ~ lambda^-2`: `P(lambda_min) lambda_min^5 / (3 (gamma-1))`).
///
/// Inward of `lambda ~ 1e-2` the density falls below 1e-8 and the `1/G` terms amplify
/// rounding: keep `lambda_min >= 1e-2` (the tail there is below 1e-6 of `I`).
pub fn profile(gamma: f64, lambda_min: f64, steps: usize) -> (Vec<Profile>, f64) {
    // y = (G, V, P, J), J' = -(G V^2/2 + P/(gamma-1)) lambda^5 so that J(x_end) = I.
    let f = |x: f64, y: [f64; 4]| -> [f64; 4] {
        let d = derivs(gamma, [y[0], y[1], y[2]]);
        let e = -(y[0] * y[1] * y[1] / 2.0 + y[2] / (gamma - 1.0)) * (5.0 * x).exp();
        [d[0], d[1], d[2], e]
    };
    let add = |y: [f64; 4], k: [f64; 4], s: f64| {
        [
            y[0] + s * k[0],
            y[1] + s * k[1],
            y[2] + s * k[2],
            y[3] + s * k[3],
        ]
    };
    let mut y = [
        (gamma + 1.0) / (gamma - 1.0),
        2.0 / (gamma + 1.0),
        2.0 / (gamma + 1.0),
        0.0,
    ];
    let h = lambda_min.ln() / steps as f64; // negative: inward
    let mut x = 0.0f64;
    let mut out = Vec::with_capacity(steps + 1);
    out.push(Profile {
        lambda: 1.0,
        g: y[0],
        v: y[1],
        p: y[2],
    });
    for _ in 0..steps {
        let k1 = f(x, y);
        let k2 = f(x + h / 2.0, add(y, k1, h / 2.0));
        let k3 = f(x + h / 2.0, add(y, k2, h / 2.0));
        let k4 = f(x + h, add(y, k3, h));
        for c in 0..4 {
            y[c] += h / 6.0 * (k1[c] + 2.0 * k2[c] + 2.0 * k3[c] + k4[c]);
        }
        x += h;
        out.push(Profile {
            lambda: x.exp(),
            g: y[0],
            v: y[1],
            p: y[2],
        });
    }
    let tail = y[2] * lambda_min.powi(5) / (3.0 * (gamma - 1.0));
    (out, y[3] + tail)
}

/// `xi0(gamma)` of `R = xi0 (E t^2 / rho0)^(1/5)`.
pub fn xi0(gamma: f64) -> f64 {
    let (_, i) = profile(gamma, 1e-2, 20_000);
    (16.0 * std::f64::consts::PI / 25.0 * i).powf(-0.2)
}

/// The shock radius at time `t` of a blast of energy `e` in density `rho0`.
pub fn shock_radius(gamma: f64, e: f64, rho0: f64, t: f64) -> f64 {
    xi0(gamma) * (e * t * t / rho0).powf(0.2)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Published values: xi0 = 1.15167 for gamma = 5/3 and 1.03275 for gamma = 1.4
    /// (J. R. Kamm and F. X. Timmes, *On Efficient Generation of Numerically Robust
    /// Sedov Solutions*, LA-UR-07-2849, 2007, table of alpha; xi0 = alpha^(-1/5)).
    #[test]
    fn xi0_matches_published_values() {
        let x53 = xi0(5.0 / 3.0);
        let x14 = xi0(1.4);
        assert!((x53 - 1.15167).abs() < 2e-5, "gamma 5/3: {x53}");
        assert!((x14 - 1.03275).abs() < 5e-5, "gamma 1.4: {x14}");
    }

    /// The integration converges: halving the step changes xi0 by less than 1e-9.
    #[test]
    fn integration_converges() {
        let (_, a) = profile(5.0 / 3.0, 1e-2, 10_000);
        let (_, b) = profile(5.0 / 3.0, 1e-2, 20_000);
        assert!(((a - b) / b).abs() < 1e-9, "{a} vs {b}");
    }

    /// Toward the centre V approaches 1/gamma (a finite central pressure needs
    /// P ~ lambda^-2; with G'/G = -3V/(V-1) the entropy equation then gives
    /// V = (2 - 2 alpha)/(3 gamma alpha) = 1/gamma) and the density vanishes.
    #[test]
    fn centre_limits() {
        let g = 5.0 / 3.0;
        let (p, _) = profile(g, 2e-2, 20_000);
        let last = p.last().unwrap();
        assert!((last.v - 1.0 / g).abs() < 1e-4, "V {}", last.v);
        assert!(last.g < 1e-7, "G {}", last.g);
    }
}
