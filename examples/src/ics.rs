//! Initial conditions: a Plummer sphere in virial equilibrium, cubic lattices.

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

/// Particles: positions and velocities as `[x, y, z]` triples, and masses.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Particles {
    /// Positions.
    pub x: Vec<[f64; 3]>,
    /// Velocities.
    pub v: Vec<[f64; 3]>,
    /// Masses.
    pub m: Vec<f64>,
}

impl Particles {
    /// How many.
    pub fn len(&self) -> usize {
        self.m.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.m.is_empty()
    }

    /// Moves the centre of mass to the origin and removes its velocity.
    pub fn to_centre_of_mass(&mut self) {
        let mt: f64 = self.m.iter().sum();
        for k in 0..3 {
            let cx: f64 = self
                .x
                .iter()
                .zip(&self.m)
                .map(|(x, m)| x[k] * m)
                .sum::<f64>()
                / mt;
            let cv: f64 = self
                .v
                .iter()
                .zip(&self.m)
                .map(|(v, m)| v[k] * m)
                .sum::<f64>()
                / mt;
            self.x.iter_mut().for_each(|x| x[k] -= cx);
            self.v.iter_mut().for_each(|v| v[k] -= cv);
        }
    }
}

/// A unit vector in a uniformly random direction.
fn direction(rng: &mut StdRng) -> [f64; 3] {
    let z: f64 = rng.random_range(-1.0..1.0);
    let phi: f64 = rng.random_range(0.0..std::f64::consts::TAU);
    let s = (1.0 - z * z).sqrt();
    [s * phi.cos(), s * phi.sin(), z]
}

/// A Plummer sphere of `n` equal masses in Hénon units (G = M = 1, E = -1/4, scale radius
/// 3 pi / 16), truncated at `rmax` scale radii, sampled as Aarseth, Hénon and Wielen
/// (1974, A&A 37, 183) describe: radii from the cumulative mass, speeds by rejection from
/// the distribution function `g(q) = q^2 (1 - q^2)^(7/2)` of `q = v / v_esc`.
pub fn plummer(n: usize, rmax: f64, seed: u64) -> Particles {
    let mut rng = StdRng::seed_from_u64(seed);
    let a = 3.0 * std::f64::consts::PI / 16.0;
    let mut p = Particles::default();
    while p.len() < n {
        let u: f64 = rng.random_range(1e-10..1.0);
        let r = 1.0 / (u.powf(-2.0 / 3.0) - 1.0).sqrt();
        if r > rmax {
            continue;
        }
        let q = loop {
            let q: f64 = rng.random_range(0.0..1.0);
            let g: f64 = rng.random_range(0.0..0.1);
            if g < q * q * (1.0 - q * q).powf(3.5) {
                break q;
            }
        };
        let vesc = 2f64.sqrt() * (1.0 + r * r).powf(-0.25);
        let (dx, dv) = (direction(&mut rng), direction(&mut rng));
        p.x.push(dx.map(|c| c * r * a));
        // Velocities scale as 1 / sqrt(a) to Hénon units.
        p.v.push(dv.map(|c| c * q * vesc / a.sqrt()));
        p.m.push(1.0 / n as f64);
    }
    p.to_centre_of_mass();
    p
}

/// Points of a simple cubic lattice of `nx x ny x nz` cells of side `dx`, cell centres, from
/// `origin`.
pub fn lattice(nx: usize, ny: usize, nz: usize, dx: f64, origin: [f64; 3]) -> Vec<[f64; 3]> {
    let mut out = Vec::with_capacity(nx * ny * nz);
    for i in 0..nx {
        for j in 0..ny {
            for k in 0..nz {
                out.push([
                    origin[0] + (i as f64 + 0.5) * dx,
                    origin[1] + (j as f64 + 0.5) * dx,
                    origin[2] + (k as f64 + 0.5) * dx,
                ]);
            }
        }
    }
    out
}

/// Total kinetic and potential energy (direct sum, f64, softening `eps`).
pub fn energies(p: &Particles, eps: f64) -> (f64, f64) {
    let kin: f64 =
        p.v.iter()
            .zip(&p.m)
            .map(|(v, m)| 0.5 * m * (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]))
            .sum();
    let mut pot = 0.0;
    for i in 0..p.len() {
        for j in i + 1..p.len() {
            let d = [0, 1, 2].map(|k| p.x[i][k] - p.x[j][k]);
            let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2] + eps * eps;
            pot -= p.m[i] * p.m[j] / r2.sqrt();
        }
    }
    (kin, pot)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A sampled Plummer sphere is in virial equilibrium (2K + W = 0) and has E = -1/4 in
    /// Hénon units, within the sampling noise of N = 4096 (a few per cent; the truncation
    /// at 20 scale radii removes under 0.1% of the mass).
    #[test]
    fn plummer_has_henon_energy_and_is_virialised() {
        let p = plummer(4096, 20.0, 7);
        let (k, w) = energies(&p, 0.0);
        let e = k + w;
        assert!((e + 0.25).abs() < 0.01, "E = {e}");
        let virial = 2.0 * k / -w;
        assert!((virial - 1.0).abs() < 0.05, "2K/|W| = {virial}");
    }

    #[test]
    fn lattice_counts_and_spacing() {
        let l = lattice(2, 3, 4, 0.5, [0.0; 3]);
        assert_eq!(l.len(), 24);
        assert_eq!(l[0], [0.25, 0.25, 0.25]);
        assert_eq!(l[23], [0.75, 1.25, 1.75]);
    }
}
