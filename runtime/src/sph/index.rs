//! The neighbour search: a cell list of our own, and the j-lists of the three algorithms.
//!
//! The particles are sorted into a uniform grid of cells (a counting sort, O(N)), cells
//! numbered row by row (x fastest). That sorted order is the **global order** of a step:
//! every j-list is a subsequence of it, so that the float accumulators see the same
//! non-zero terms in the same order whichever algorithm built the list (terms beyond
//! `2 h_ij` are exact zeros, which leave a float sum as it is). A sphere query walks the
//! cells of the sphere's bounding cube z, then y, then x, i.e. in increasing cell number,
//! and keeps the particles inside the sphere: its list comes out in global order without
//! a sort.
//!
//! Search radii. Stage 1 and 2 see a pair where `r_ij < 2 h_ij = h_i + h_j` (the top-hat
//! of eq. 7 and the spline's support), so particle i needs every j within `h_i + h_max`.
//! The pipeline decides `q^2 < 4` in its own rounded arithmetic, so the lists take a
//! margin: a relative `2^-10` of the radius (the pipeline's `q^2` carries about 8 roundings
//! of `2^-17`), plus `2^-15` of the largest coordinate (each position is rounded to 17
//! bits before the difference is formed). Extra pairs in a list cost pipeline time, never
//! bits.
//!
//! The groups of algorithm B are the particles of a coarser grid's cells, the coarse
//! cell's width chosen so that a uniform gas puts about `n_group` particles in each; a
//! fuller coarse cell is cut into parts of at most `n_group` (in global order). The
//! group's list holds every j within `R + h_gmax + h_max` of the centre of its bounding
//! box, `R` the largest distance of a member from that centre, `h_gmax` the largest `h`
//! of the group (the seed's bounding sphere plus `2 h_max`, tightened).

/// Relative margin of every search radius (see the module text).
pub const RADIUS_MARGIN: f64 = 1.0 / 1024.0;
/// Margin per unit of the largest coordinate (see the module text).
pub const POSITION_MARGIN: f64 = 1.0 / 32768.0;

/// Particles sorted into cells.
#[derive(Debug, Clone)]
pub struct CellList {
    /// Global order: `order[k]` is the caller's index of the `k`-th particle.
    pub order: Vec<u32>,
    /// Positions in global order.
    pub x: Vec<[f64; 3]>,
    origin: [f64; 3],
    width: f64,
    dims: [usize; 3],
    /// `start[c] .. start[c + 1]`: the particles of cell `c` (global order).
    start: Vec<u32>,
}

fn cell_coord(x: f64, origin: f64, inv_w: f64, dim: usize) -> usize {
    // `c as usize` truncates, which is the floor for c > 0 (and saturates far beyond
    // `dim`); NaN gives 0, as the floor of NaN did. No libm `floor` call on targets
    // without SSE4.1's rounding instruction.
    let c = (x - origin) * inv_w;
    if c.is_nan() || c <= 0.0 {
        0
    } else {
        (c as usize).min(dim - 1)
    }
}

impl CellList {
    /// Sorts `x` into cells of width about `width` (> 0; the grid is made coarser when
    /// it would have more than about 4 cells per particle).
    pub fn new(x: &[[f64; 3]], width: f64) -> CellList {
        let n = x.len();
        let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
        for p in x {
            for a in 0..3 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        if n == 0 {
            lo = [0.0; 3];
            hi = [0.0; 3];
        }
        let ext = [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]];
        let max_cells = (4 * n).max(1) as f64;
        let mut w = if width.is_finite() && width > 0.0 {
            width
        } else {
            1.0
        };
        let cells = |w: f64| ext.iter().map(|e| (e / w).floor() + 1.0).product::<f64>();
        while cells(w) > max_cells {
            w *= 1.25;
        }
        let dims = [0, 1, 2].map(|a| (ext[a] / w).floor() as usize + 1);
        let ncell = dims[0] * dims[1] * dims[2];
        let inv_w = 1.0 / w;
        let cell_of = |p: &[f64; 3]| {
            let c = [0, 1, 2].map(|a| cell_coord(p[a], lo[a], inv_w, dims[a]));
            (c[2] * dims[1] + c[1]) * dims[0] + c[0]
        };
        let mut start = vec![0u32; ncell + 1];
        let cell: Vec<u32> = x.iter().map(|p| cell_of(p) as u32).collect();
        for &c in &cell {
            start[c as usize + 1] += 1;
        }
        for c in 0..ncell {
            start[c + 1] += start[c];
        }
        let mut fill = start.clone();
        let mut order = vec![0u32; n];
        for (p, &c) in cell.iter().enumerate() {
            let k = &mut fill[c as usize];
            order[*k as usize] = p as u32;
            *k += 1;
        }
        let xs = order.iter().map(|&p| x[p as usize]).collect();
        CellList {
            order,
            x: xs,
            origin: lo,
            width: w,
            dims,
            start,
        }
    }

    /// Number of particles.
    pub fn len(&self) -> usize {
        self.order.len()
    }

    /// Whether there are no particles.
    pub fn is_empty(&self) -> bool {
        self.order.is_empty()
    }

    /// The cell width used.
    pub fn width(&self) -> f64 {
        self.width
    }

    /// Appends to `out`, in global order, every particle `k` with `|x_k - c| <= r`.
    pub fn sphere(&self, c: [f64; 3], r: f64, out: &mut Vec<u32>) {
        if self.is_empty() {
            return;
        }
        let inv_w = 1.0 / self.width;
        let lo = [0, 1, 2].map(|a| cell_coord(c[a] - r, self.origin[a], inv_w, self.dims[a]));
        let hi = [0, 1, 2].map(|a| cell_coord(c[a] + r, self.origin[a], inv_w, self.dims[a]));
        let r2 = r * r;
        for z in lo[2]..=hi[2] {
            for y in lo[1]..=hi[1] {
                let row = (z * self.dims[1] + y) * self.dims[0];
                let (a, b) = (
                    self.start[row + lo[0]] as usize,
                    self.start[row + hi[0] + 1] as usize,
                );
                for (k, p) in self.x[a..b].iter().enumerate() {
                    let d = [p[0] - c[0], p[1] - c[1], p[2] - c[2]];
                    if d[0] * d[0] + d[1] * d[1] + d[2] * d[2] <= r2 {
                        out.push((a + k) as u32);
                    }
                }
            }
        }
    }

    /// The particles of each cell, for checks within cells: `(first, end)` in global
    /// order, empty cells left out.
    pub fn cells(&self) -> impl Iterator<Item = (usize, usize)> + '_ {
        self.start
            .windows(2)
            .map(|w| (w[0] as usize, w[1] as usize))
            .filter(|(a, b)| b > a)
    }
}

/// One unit of pipeline work: i-particles and the j-list they see, both as positions in
/// the global order.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Group {
    /// The i-particles.
    pub i: Vec<u32>,
    /// The j-particles, ascending.
    pub j: Vec<u32>,
}

/// The search radius of particle i against every j: `h_i + h_max` with the margins
/// (module text).
pub fn radius(h_i: f64, h_max: f64, x_max: f64) -> f64 {
    (h_i + h_max) * (1.0 + RADIUS_MARGIN) + POSITION_MARGIN * x_max
}

/// Algorithm A: one list per i-particle, the particles within [`radius`].
pub fn lists_a(cells: &CellList, h: &[f64], h_max: f64, x_max: f64) -> Vec<Group> {
    let mut out = Vec::with_capacity(cells.len());
    for (k, (&x, &hk)) in cells.x.iter().zip(h).enumerate() {
        let mut j = Vec::new();
        cells.sphere(x, radius(hk, h_max, x_max), &mut j);
        out.push(Group {
            i: vec![k as u32],
            j,
        });
    }
    out
}

/// The groups of algorithm B (module text): members, as positions in the global order.
pub fn groups_b(cells: &CellList, n_group: usize) -> Vec<Vec<u32>> {
    let n = cells.len();
    if n == 0 {
        return Vec::new();
    }
    let n_group = n_group.max(1);
    // A coarse grid with about n_group particles per occupied cell of a uniform gas.
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for p in &cells.x {
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    let ext = [0, 1, 2].map(|a| (hi[a] - lo[a]).max(f64::MIN_POSITIVE));
    let volume: f64 = ext.iter().product();
    let width = (volume * n_group as f64 / n as f64).cbrt();
    let coarse = CellList::new(&cells.x, width);
    let mut groups = Vec::with_capacity(n / n_group + 1);
    for (a, b) in coarse.cells() {
        // Members in global order (the coarse list's order maps into cells' order).
        let mut members: Vec<u32> = coarse.order[a..b].to_vec();
        members.sort_unstable();
        let parts = members.len().div_ceil(n_group);
        let per = members.len().div_ceil(parts);
        for part in members.chunks(per) {
            groups.push(part.to_vec());
        }
    }
    groups
}

/// Particles a sphere of radius `r` holds at the cell list's mean density (at most all).
fn expected(cells: &CellList, r: f64) -> usize {
    let cell_volume = cells.width.powi(3);
    let ncell = (cells.dims[0] * cells.dims[1] * cells.dims[2]) as f64;
    let mean = cells.len() as f64 / (ncell * cell_volume);
    let v = 4.2 * r * r * r * mean;
    (v.max(0.0) as usize).min(cells.len())
}

/// Algorithm B: one list per group of [`groups_b`].
pub fn lists_b(cells: &CellList, h: &[f64], h_max: f64, x_max: f64, n_group: usize) -> Vec<Group> {
    let groups = groups_b(cells, n_group);
    let mut out = Vec::with_capacity(groups.len());
    for i in groups {
        let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
        let mut hg = 0.0f64;
        for &k in &i {
            let p = cells.x[k as usize];
            for a in 0..3 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
            hg = hg.max(h[k as usize]);
        }
        let c = [0, 1, 2].map(|a| 0.5 * (lo[a] + hi[a]));
        let mut r2 = 0.0f64;
        for &k in &i {
            let p = cells.x[k as usize];
            let d = [p[0] - c[0], p[1] - c[1], p[2] - c[2]];
            r2 = r2.max(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
        }
        let r = r2.sqrt() + radius(hg, h_max, x_max);
        // Room for the sphere's expected share of a uniform gas, so that the list grows
        // without copies in the common case.
        let mut j = Vec::with_capacity(expected(cells, r));
        cells.sphere(c, r, &mut j);
        out.push(Group { i, j });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn points(n: usize, seed: u64) -> Vec<[f64; 3]> {
        let mut s = seed;
        let mut next = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        (0..n).map(|_| [next(), next(), next()]).collect()
    }

    #[test]
    fn sphere_queries_equal_brute_force_in_global_order() {
        let x = points(3000, 5);
        for w in [0.03, 0.1, 0.5, 3.0] {
            let cl = CellList::new(&x, w);
            let mut sorted = cl.order.clone();
            sorted.sort_unstable();
            assert_eq!(sorted, (0..3000).collect::<Vec<u32>>(), "a permutation");
            for (q, r) in [(0usize, 0.07), (17, 0.2), (2999, 0.011), (5, 2.0)] {
                let c = x[q];
                let mut got = Vec::new();
                cl.sphere(c, r, &mut got);
                let want: Vec<u32> = (0..3000u32)
                    .filter(|&k| {
                        let p = cl.x[k as usize];
                        let d = [p[0] - c[0], p[1] - c[1], p[2] - c[2]];
                        d[0] * d[0] + d[1] * d[1] + d[2] * d[2] <= r * r
                    })
                    .collect();
                assert_eq!(got, want, "width {w}, query {q}, radius {r}");
            }
        }
    }

    #[test]
    fn groups_cover_every_particle_once_and_lists_hold_every_neighbour() {
        let x = points(2000, 9);
        let h: Vec<f64> = (0..2000)
            .map(|k| 0.04 + 0.01 * ((k % 7) as f64) / 7.0)
            .collect();
        let cl = CellList::new(&x, 0.1);
        let hs: Vec<f64> = cl.order.iter().map(|&p| h[p as usize]).collect();
        let h_max = hs.iter().cloned().fold(0.0, f64::max);
        let b = lists_b(&cl, &hs, h_max, 1.0, 64);
        let mut seen = vec![0u32; 2000];
        for g in &b {
            assert!(g.i.len() <= 64 && !g.i.is_empty());
            assert!(g.j.windows(2).all(|w| w[0] < w[1]), "ascending");
            for &i in &g.i {
                seen[i as usize] += 1;
                // Every true neighbour of i is in the group's list.
                for k in 0..2000 {
                    let (p, q) = (cl.x[i as usize], cl.x[k]);
                    let r = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2))
                        .sqrt();
                    if r < hs[i as usize] + hs[k] {
                        assert!(g.j.binary_search(&(k as u32)).is_ok(), "{i} misses {k}");
                    }
                }
            }
        }
        assert!(seen.iter().all(|&s| s == 1), "each particle in one group");
        let a = lists_a(&cl, &hs, h_max, 1.0);
        assert_eq!(a.len(), 2000);
        let (la, lb): (usize, usize) = (
            a.iter().map(|g| g.j.len()).sum(),
            b.iter().map(|g| g.j.len() * g.i.len()).sum(),
        );
        assert!(
            lb > la,
            "B's lists are longer than A's ({lb} vs {la} pairs)"
        );
    }
}
