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
//! group's list holds every j within `h_gmax + h_max` (with the margins) of the group's
//! bounding box, `h_gmax` the largest `h` of the group. The seed's list is every j within
//! its bounding sphere plus `2 h_max`; the box's neighbourhood lies inside that sphere
//! and still holds every j within `h_i + h_j` of a member, so the lists are shorter
//! (fewer pairs and fewer j-particles sent) with the same neighbours, and the query walks
//! only the rows of cells the region meets.

/// Relative margin of every search radius (see the module text).
pub const RADIUS_MARGIN: f64 = 1.0 / 1024.0;
/// Margin per unit of the largest coordinate (see the module text).
pub const POSITION_MARGIN: f64 = 1.0 / 32768.0;

/// A uniform grid over the bounding box of a point set: cells numbered row by row (x
/// fastest), points beyond the last cell (rounding) clamped into it.
#[derive(Debug, Clone, Copy)]
struct Grid {
    origin: [f64; 3],
    width: f64,
    inv_w: f64,
    dims: [usize; 3],
}

impl Grid {
    /// Cells of width about `width` (> 0) over the bounding box of `x`, made coarser
    /// when there would be more than about 4 cells per point.
    fn new(x: &[[f64; 3]], width: f64) -> Grid {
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
        Grid {
            origin: lo,
            width: w,
            inv_w: 1.0 / w,
            dims: [0, 1, 2].map(|a| (ext[a] / w).floor() as usize + 1),
        }
    }

    fn ncell(&self) -> usize {
        self.dims[0] * self.dims[1] * self.dims[2]
    }

    /// The cell coordinate of `v` along axis `a`.
    #[inline]
    fn coord(&self, v: f64, a: usize) -> usize {
        cell_coord(v, self.origin[a], self.inv_w, self.dims[a])
    }

    #[inline]
    fn cell_of(&self, p: &[f64; 3]) -> u32 {
        // Three scalar calls: the compiler keeps them in registers (an array `map` here
        // cost a tenth of the plan).
        let (cx, cy, cz) = (
            self.coord(p[0], 0),
            self.coord(p[1], 1),
            self.coord(p[2], 2),
        );
        ((cz * self.dims[1] + cy) * self.dims[0] + cx) as u32
    }

    /// A lower bound of the distance along axis `a` from cell coordinate `c` to the
    /// interval `[lo, hi]` (0 where they overlap): the cell's slab widened by a millionth
    /// of a cell, so that a point rounded into the cell is never farther than its slab.
    fn gap(&self, a: usize, c: usize, lo: f64, hi: f64) -> f64 {
        let slack = 1e-6 * self.width;
        let s0 = self.origin[a] + c as f64 * self.width - slack;
        let s1 = self.origin[a] + (c + 1) as f64 * self.width + slack;
        (lo - s1).max(s0 - hi).max(0.0)
    }
}

/// A stable counting sort of points by cell: `(start, order)` with the points of cell
/// `c` at `order[start[c] .. start[c + 1]]`, each cell's in their order in `cell`.
fn counting_sort(cell: &[u32], ncell: usize) -> (Vec<u32>, Vec<u32>) {
    let mut start = vec![0u32; ncell + 1];
    for &c in cell {
        start[c as usize + 1] += 1;
    }
    for c in 0..ncell {
        start[c + 1] += start[c];
    }
    let mut fill = start[..ncell].to_vec();
    let mut order = vec![0u32; cell.len()];
    for (p, &c) in cell.iter().enumerate() {
        let k = &mut fill[c as usize];
        order[*k as usize] = p as u32;
        *k += 1;
    }
    (start, order)
}

/// Particles sorted into cells.
#[derive(Debug, Clone)]
pub struct CellList {
    /// Global order: `order[k]` is the caller's index of the `k`-th particle.
    pub order: Vec<u32>,
    /// Positions in global order.
    pub x: Vec<[f64; 3]>,
    grid: Grid,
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
        let grid = Grid::new(x, width);
        let cell: Vec<u32> = x.iter().map(|p| grid.cell_of(p)).collect();
        let (start, order) = counting_sort(&cell, grid.ncell());
        let xs = order.iter().map(|&p| x[p as usize]).collect();
        CellList {
            order,
            x: xs,
            grid,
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
        self.grid.width
    }

    /// Appends to `out`, in global order, every particle `k` with `|x_k - c| <= r`.
    pub fn sphere(&self, c: [f64; 3], r: f64, out: &mut Vec<u32>) {
        self.near_box(c, c, r, out);
    }

    /// Appends to `out`, in global order, every particle `k` within `r` of the box
    /// `[lo, hi]` (`lo <= hi` on each axis; distance 0 inside it): a sphere query when
    /// `lo = hi`. Rows of cells (z, then y) farther than `r` from the box are skipped,
    /// and each row is walked over the cells its part of the region spans.
    pub fn near_box(&self, lo: [f64; 3], hi: [f64; 3], r: f64, out: &mut Vec<u32>) {
        if self.is_empty() || r.is_nan() || r < 0.0 {
            return;
        }
        let g = &self.grid;
        let r2 = r * r;
        let (z0, z1) = (g.coord(lo[2] - r, 2), g.coord(hi[2] + r, 2));
        let (y0, y1) = (g.coord(lo[1] - r, 1), g.coord(hi[1] + r, 1));
        for z in z0..=z1 {
            let gz = g.gap(2, z, lo[2], hi[2]);
            let rz = r2 - gz * gz;
            if rz < 0.0 {
                continue;
            }
            for y in y0..=y1 {
                let gy = g.gap(1, y, lo[1], hi[1]);
                let ry = rz - gy * gy;
                if ry < 0.0 {
                    continue;
                }
                // A millionth of a cell more, for the roundings of `ry` and its root.
                let rx = ry.sqrt() + 1e-6 * g.width;
                let (x0, x1) = (g.coord(lo[0] - rx, 0), g.coord(hi[0] + rx, 0));
                let row = (z * g.dims[1] + y) * g.dims[0];
                let (a, b) = (
                    self.start[row + x0] as usize,
                    self.start[row + x1 + 1] as usize,
                );
                for (k, p) in self.x[a..b].iter().enumerate() {
                    let d = [0, 1, 2].map(|c| (lo[c] - p[c]).max(p[c] - hi[c]).max(0.0));
                    let keep = d[0] * d[0] + d[1] * d[1] + d[2] * d[2] <= r2;
                    // Branch-free: write the index, keep it only if inside.
                    let len = out.len();
                    out.push((a + k) as u32);
                    out.truncate(len + keep as usize);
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
    let coarse = Grid::new(&cells.x, width);
    let cell: Vec<u32> = cells.x.iter().map(|p| coarse.cell_of(p)).collect();
    // A stable sort of the global order: each coarse cell's members stay ascending.
    let (start, members) = counting_sort(&cell, coarse.ncell());
    let mut groups = Vec::with_capacity(n / n_group + 1);
    for w in start.windows(2) {
        let members = &members[w[0] as usize..w[1] as usize];
        if members.is_empty() {
            continue;
        }
        let parts = members.len().div_ceil(n_group);
        let per = members.len().div_ceil(parts);
        for part in members.chunks(per) {
            groups.push(part.to_vec());
        }
    }
    groups
}

/// Particles the region within `r` of the box `[lo, hi]` holds at the cell list's mean
/// density, a tenth more (at most all).
fn expected(cells: &CellList, lo: [f64; 3], hi: [f64; 3], r: f64) -> usize {
    let g = &cells.grid;
    let mean = cells.len() as f64 / (g.ncell() as f64 * g.width.powi(3));
    let l = [0, 1, 2].map(|a| (hi[a] - lo[a]).max(0.0));
    let pi = std::f64::consts::PI;
    let v = l[0] * l[1] * l[2]
        + 2.0 * r * (l[0] * l[1] + l[1] * l[2] + l[0] * l[2])
        + pi * r * r * (l[0] + l[1] + l[2])
        + 4.0 / 3.0 * pi * r * r * r;
    ((1.1 * v * mean).max(0.0) as usize).min(cells.len())
}

/// Algorithm B: one list per group of [`groups_b`], every particle within
/// [`radius`]`(h_gmax, h_max)` of the group's bounding box.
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
        let r = radius(hg, h_max, x_max);
        // Room for the region's expected share of a uniform gas, so that the list grows
        // without copies in the common case.
        let mut j = Vec::with_capacity(expected(cells, lo, hi, r));
        cells.near_box(lo, hi, r, &mut j);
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
    fn box_queries_equal_brute_force_in_global_order() {
        let x = points(3000, 11);
        for w in [0.02, 0.07, 0.3, 3.0] {
            let cl = CellList::new(&x, w);
            for (lo, hi, r) in [
                ([0.2, 0.3, 0.4], [0.25, 0.31, 0.5], 0.05),
                ([0.0, 0.0, 0.0], [0.1, 0.1, 0.1], 0.13),
                ([0.9, 0.5, 0.95], [1.0, 0.6, 1.0], 0.2),
                ([0.5, 0.5, 0.5], [0.5, 0.5, 0.5], 0.3),
                ([-0.4, 0.3, 0.3], [-0.2, 0.4, 0.4], 0.25),
                ([0.1, 0.1, 0.1], [0.9, 0.9, 0.9], 0.0),
            ] {
                let mut got = Vec::new();
                cl.near_box(lo, hi, r, &mut got);
                let want: Vec<u32> = (0..3000u32)
                    .filter(|&k| {
                        let p = cl.x[k as usize];
                        let d = [0, 1, 2].map(|a| (lo[a] - p[a]).max(p[a] - hi[a]).max(0.0));
                        d[0] * d[0] + d[1] * d[1] + d[2] * d[2] <= r * r
                    })
                    .collect();
                assert!(!want.is_empty() || r == 0.0, "a query that finds something");
                assert_eq!(got, want, "width {w}, box {lo:?} .. {hi:?}, radius {r}");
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
