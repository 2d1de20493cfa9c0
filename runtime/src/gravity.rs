//! Gravity that reads like the physics: [`Gravity`].
//!
//! `a_i = sum_j m_j (x_j - x_i) / (r_ij^2 + eps_i^2)^(3/2)` and `p_i = sum_j m_j /
//! (r_ij^2 + eps_i^2)^(1/2)` (G = 1, the potential positive and with the self term when i
//! is among the j, as GRAPE-5 returns them) on any [`Backend`]:
//!
//! ```
//! use progrape::gravity::{Gravity, Softening};
//! use progrape::DeviceSpec;
//!
//! let mut g = Gravity::open(&DeviceSpec::Emulator, "gravity_g5").expect("opens");
//! g.set_range(-1.0, 1.0, 1e-4).expect("range");
//! let x = [[0.1, 0.0, 0.0], [-0.1, 0.0, 0.0]];
//! g.set_j(&x, &[0.01, 0.01]).expect("j");
//! let f = g.forces(&x, &Softening::All(0.01)).expect("forces");
//! assert!(f.a[0][0] < 0.0 && f.a[1][0] > 0.0);
//! ```
//!
//! - **Range.** [`Gravity::set_range`]`(xmin, xmax, mmin)` as GRAPE's `g5_set_range`, or
//!   [`Gravity::range_from_data`] with a margin, which returns (and logs) what it chose.
//!   Pipelines with a power-of-two fixed-point window (`xsize`, as `gravity_g5`) get
//!   `xsize = xmax - xmin` and positions shifted by the window's centre before the
//!   conversion (the forces depend on differences only); pipelines with `xmin`/`xmax` get
//!   them as they are; a pipeline without position parameters (`gravity_f32`) only
//!   `mmin`, if it has one.
//! - **Inputs the pipeline cannot represent** are errors naming the particle and what to
//!   change ([`Error::Input`]): NaN or infinite values, positions outside the range,
//!   separations of half the range or more (the fixed-point difference would wrap),
//!   masses outside the logarithmic field. Masses below `mmin` are counted and warned
//!   about ([`JReport`]): their forces fall under the accumulator's resolution.
//! - **j** is set once ([`Gravity::set_j`]) and serves any number of
//!   [`Gravity::forces`] calls, split over the j-memory and summed as the board sums.

use crate::backend::{self, Backend, BackendOptions};
use crate::error::{Error, Result};
use crate::spec::DeviceSpec;
use pgr::emu::{EmuError, HostArrays};

/// `mmin` of [`Gravity::range_from_data`] relative to the lightest mass: 2^-14 (the
/// accumulator then keeps the lightest particle's forces; `docs/accuracy.md`).
pub const MMIN_HEADROOM: f64 = 1.0 / 16384.0;

/// `mmin` of [`Gravity::range_from_data`] relative to the heaviest mass at least: 2^-32
/// (`gravity_g5`'s log field holds `m / mmin` below 2^32.62).
pub const MMIN_CEILING: f64 = 1.0 / 4294967296.0;

/// The softening length of the i-particles (eps, not eps^2).
#[derive(Debug, Clone, PartialEq)]
pub enum Softening {
    /// One for all (GRAPE's `g5_set_eps_to_all`).
    All(f64),
    /// One per i-particle (GRAPE's `g5_set_eps`).
    PerParticle(Vec<f64>),
    /// eps^2, one per i-particle (GRAPE's `g5_set_xei`, which takes the squares).
    Squared(Vec<f64>),
}

/// The range of positions and the smallest mass the pipeline resolves.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Range {
    /// Lower bound of every coordinate.
    pub xmin: f64,
    /// Upper bound of every coordinate.
    pub xmax: f64,
    /// The smallest mass (the masses' scale: `m / mmin` goes into the log field).
    pub mmin: f64,
}

/// What [`Gravity::set_j`] noticed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct JReport {
    /// Masses below `mmin` (non-zero): their forces fall under the accumulator's
    /// resolution.
    pub below_mmin: usize,
    /// The first of them.
    pub first_below: Option<usize>,
}

/// Forces and potentials on the i-particles.
#[derive(Debug, Clone, PartialEq)]
pub struct Forces {
    /// Accelerations.
    pub a: Vec<[f64; 3]>,
    /// Potentials (positive), when the pipeline computes them (`gravity_g5` does;
    /// `gravity_lns17` and `gravity_f32` do not).
    pub p: Option<Vec<f64>>,
}

/// How a pipeline takes the position range.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Window {
    /// `xsize`: positions shifted by the centre.
    Size,
    /// `xmin`, `xmax`.
    Bounds,
    /// No position parameters.
    None,
}

/// A gravity pipeline on a backend (see the module text).
pub struct Gravity {
    backend: Box<dyn Backend>,
    window: Window,
    has_mmin: bool,
    range: Option<Range>,
    /// The j-set's positions (for the separation check), shifted.
    j_box: Option<[(f64, usize, f64, usize); 3]>,
    nj: usize,
}

fn input(role: &'static str, particle: usize, what: String, hint: &str) -> Error {
    Error::Input {
        role,
        particle,
        what,
        hint: hint.to_string(),
    }
}

fn check_finite(role: &'static str, name: &str, v: &[[f64; 3]]) -> Result<()> {
    for (p, x) in v.iter().enumerate() {
        if let Some(k) = x.iter().position(|c| !c.is_finite()) {
            return Err(input(
                role,
                p,
                format!("{name}[{k}] = {}", x[k]),
                "every coordinate must be a finite number",
            ));
        }
    }
    Ok(())
}

impl Gravity {
    /// Opens the backend `spec` names and loads `pipeline` (a shipped gravity pipeline or
    /// a `.pgb` path).
    pub fn open(spec: &DeviceSpec, pipeline: &str) -> Result<Gravity> {
        Gravity::open_with(spec, pipeline, &BackendOptions::default())
    }

    /// As [`Gravity::open`] with options.
    pub fn open_with(spec: &DeviceSpec, pipeline: &str, opts: &BackendOptions) -> Result<Gravity> {
        let mut b = backend::open(spec, opts)?;
        b.load(pipeline)?;
        Gravity::on(b)
    }

    /// A gravity API on a backend with a gravity pipeline loaded (inputs `x`, `m`, `eps2`;
    /// result `a`, maybe `p`).
    pub fn on(backend: Box<dyn Backend>) -> Result<Gravity> {
        let codec = backend.codec()?;
        let name = backend.pipeline_name()?.to_string();
        let emu = codec.emulator();
        let names =
            |role| -> Vec<String> { emu.host_vars(role).into_iter().map(|(n, _, _)| n).collect() };
        use pgr::ir::Role;
        let (i, j) = (names(Role::I), names(Role::J));
        let r: Vec<String> = emu
            .pipeline()
            .interface
            .vars
            .iter()
            .filter(|v| v.role == Role::Result)
            .map(|v| v.host.trim_end_matches("[]").to_string())
            .collect();
        let ok = i.iter().any(|n| n == "x")
            && i.iter().any(|n| n == "eps2")
            && j.iter().any(|n| n == "x")
            && j.iter().any(|n| n == "m")
            && r.iter().any(|n| n == "a");
        if !ok {
            return Err(Error::WrongPipeline {
                name,
                reason: format!(
                    "not a gravity pipeline (i {i:?}, j {j:?}, results {r:?}; gravity needs i x, \
                     eps2, j x, m and the result a)"
                ),
            });
        }
        let params = codec.params();
        let window = if params.contains_key("xsize") {
            Window::Size
        } else if params.contains_key("xmin") && params.contains_key("xmax") {
            Window::Bounds
        } else {
            Window::None
        };
        let has_mmin = params.contains_key("mmin");
        Ok(Gravity {
            backend,
            window,
            has_mmin,
            range: None,
            j_box: None,
            nj: 0,
        })
    }

    /// The backend.
    pub fn backend(&self) -> &dyn Backend {
        self.backend.as_ref()
    }

    /// The backend, mutably (for what this API does not cover).
    pub fn backend_mut(&mut self) -> &mut dyn Backend {
        self.backend.as_mut()
    }

    /// i-particles computed at once (all boards).
    pub fn pipelines(&self) -> Result<usize> {
        self.backend.pipelines()
    }

    /// j-particles of one j-memory load (more are summed over several loads).
    pub fn jmem_depth(&self) -> Result<usize> {
        self.backend.jmem_depth()
    }

    /// The range of the pipeline's default parameters (`gravity_g5`: `xsize` 2 around 0,
    /// `mmin` 0.01), for callers that set none (the `g5_*` calls start with it).
    pub fn default_range(&self) -> Result<Range> {
        let p = self.backend.codec()?.emulator().params(&[])?;
        let (xmin, xmax) = match self.window {
            Window::Size => (-0.5 * p["xsize"], 0.5 * p["xsize"]),
            Window::Bounds => (p["xmin"], p["xmax"]),
            Window::None => (-1.0, 1.0),
        };
        Ok(Range {
            xmin,
            xmax,
            mmin: p.get("mmin").copied().unwrap_or(1.0),
        })
    }

    /// The range in use.
    pub fn range(&self) -> Option<Range> {
        self.range
    }

    /// Whether the pipeline computes the potential.
    pub fn has_potential(&self) -> bool {
        self.backend.codec().is_ok_and(|c| {
            c.emulator()
                .pipeline()
                .interface
                .vars
                .iter()
                .any(|v| v.role == pgr::ir::Role::Result && v.host.trim_end_matches("[]") == "p")
        })
    }

    /// Sets the range of positions and the smallest mass (GRAPE's `g5_set_range`). Forgets
    /// the j-set (converted at the old range). Refuses an empty or non-finite range and a
    /// non-positive `mmin`.
    pub fn set_range(&mut self, xmin: f64, xmax: f64, mmin: f64) -> Result<()> {
        if !(xmin.is_finite() && xmax.is_finite() && xmin < xmax) {
            return Err(Error::BadRequest {
                reason: format!(
                    "range [{xmin}, {xmax}]: give finite bounds with xmin < xmax, wide enough \
                     that every separation stays under half of it"
                ),
            });
        }
        if !(mmin.is_finite() && mmin > 0.0) {
            return Err(Error::BadRequest {
                reason: format!("mmin = {mmin}: give the smallest mass, a positive number"),
            });
        }
        let mut p: Vec<(&str, f64)> = Vec::new();
        match self.window {
            Window::Size => p.push(("xsize", xmax - xmin)),
            Window::Bounds => p.extend([("xmin", xmin), ("xmax", xmax)]),
            Window::None => {}
        }
        if self.has_mmin {
            p.push(("mmin", mmin));
        }
        self.backend.set_params(&p)?;
        self.range = Some(Range { xmin, xmax, mmin });
        self.j_box = None;
        self.nj = 0;
        Ok(())
    }

    /// Chooses a range from the data and sets it: a cube around the particles' bounding
    /// box, its side `(1 + margin)` times twice the largest extent (so that every
    /// separation stays under half of it), and `mmin` [`MMIN_HEADROOM`] times the smallest
    /// non-zero mass (at least [`MMIN_CEILING`] times the largest). Returns what it chose
    /// (also logged at `info`).
    pub fn range_from_data(&mut self, x: &[[f64; 3]], m: &[f64], margin: f64) -> Result<Range> {
        check_finite("j", "x", x)?;
        if !(margin.is_finite() && margin >= 0.0) {
            return Err(Error::BadRequest {
                reason: format!("margin {margin}: give a fraction >= 0, such as 0.1"),
            });
        }
        if x.is_empty() {
            return Err(Error::BadRequest {
                reason: "no particles to choose a range from".into(),
            });
        }
        let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
        for p in x {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        let extent = (0..3).map(|k| hi[k] - lo[k]).fold(0.0, f64::max);
        let extent = if extent > 0.0 { extent } else { 1.0 };
        let centre: f64 = (0..3).map(|k| 0.5 * (lo[k] + hi[k])).sum::<f64>() / 3.0;
        let reach = (0..3)
            .map(|k| (hi[k] - centre).abs().max((lo[k] - centre).abs()))
            .fold(0.0, f64::max);
        // Side: twice the largest separation (with the margin), and wide enough around the
        // common centre to hold every coordinate.
        let half = (extent * (1.0 + margin)).max(reach * (1.0 + margin)) * 1.0001;
        // mmin 2^-14 below the lightest mass: the accumulator then resolves the lightest
        // particle's forces (docs/accuracy.md: g5's rms error 4.4e-3 at mmin = m, 1.4e-3
        // at m / 2^14), unless the heaviest would leave the log field (m / mmin < 2^32).
        let (lo_m, hi_m) = m
            .iter()
            .copied()
            .filter(|v| v.is_finite() && *v > 0.0)
            .fold((f64::INFINITY, 0.0f64), |(a, b), v| (a.min(v), b.max(v)));
        let mmin = if lo_m.is_finite() {
            (lo_m * MMIN_HEADROOM).max(hi_m * MMIN_CEILING)
        } else {
            1.0
        };
        let r = Range {
            xmin: centre - half,
            xmax: centre + half,
            mmin,
        };
        tracing::info!(
            xmin = r.xmin,
            xmax = r.xmax,
            mmin = r.mmin,
            "gravity: range chosen from the data"
        );
        self.set_range(r.xmin, r.xmax, r.mmin)?;
        Ok(r)
    }

    fn range_or_err(&self) -> Result<Range> {
        self.range.ok_or_else(|| Error::BadRequest {
            reason: "no range: call set_range (g5_set_range) or range_from_data first".into(),
        })
    }

    /// Positions as the pipeline takes them (shifted for `xsize` windows), refusing
    /// positions outside the range.
    fn positions(&self, role: &'static str, x: &[[f64; 3]]) -> Result<Vec<f64>> {
        check_finite(role, "x", x)?;
        let r = self.range_or_err()?;
        let centre = 0.5 * (r.xmin + r.xmax);
        let mut out = Vec::with_capacity(3 * x.len());
        for (p, v) in x.iter().enumerate() {
            for (k, &c) in v.iter().enumerate() {
                if self.window != Window::None && !(c >= r.xmin && c < r.xmax) {
                    return Err(input(
                        role,
                        p,
                        format!("x[{k}] = {c} is outside the range [{}, {})", r.xmin, r.xmax),
                        "widen the range (set_range) so that it holds every particle",
                    ));
                }
                out.push(if self.window == Window::Size {
                    c - centre
                } else {
                    c
                });
            }
        }
        Ok(out)
    }

    /// Sets the j-particles (GRAPE's `g5_set_xmj` for all of them): converted once, kept
    /// on the board (or in the emulator's memory) for every following [`Gravity::forces`].
    /// On error the previous j-set stays.
    pub fn set_j(&mut self, x: &[[f64; 3]], m: &[f64]) -> Result<JReport> {
        if x.len() != m.len() {
            return Err(Error::BadRequest {
                reason: format!(
                    "{} positions and {} masses: give one mass per j-particle",
                    x.len(),
                    m.len()
                ),
            });
        }
        let r = self.range_or_err()?;
        let pos = self.positions("j", x)?;
        let mut report = JReport::default();
        for (p, &mass) in m.iter().enumerate() {
            if !mass.is_finite() || mass < 0.0 {
                return Err(input(
                    "j",
                    p,
                    format!("m = {mass}"),
                    "masses must be finite and not negative",
                ));
            }
            if mass > 0.0 && mass < r.mmin {
                report.below_mmin += 1;
                report.first_below.get_or_insert(p);
            }
        }
        if let Some(p) = report.first_below
            && self.has_mmin
        {
            tracing::warn!(
                count = report.below_mmin,
                first = p,
                mass = m[p],
                mmin = r.mmin,
                "gravity: masses below mmin; their forces fall under the accumulator's \
                 resolution (set mmin to the smallest mass)"
            );
        }
        let j = HostArrays::new(x.len())
            .with("x", pos)
            .with("m", m.to_vec());
        self.backend.set_j(&j).map_err(|e| name_particle(e, "j"))?;
        // The bounding box of j per axis (value and particle), for the separation check.
        let mut b = [(f64::INFINITY, 0usize, f64::NEG_INFINITY, 0usize); 3];
        for (p, v) in x.iter().enumerate() {
            for k in 0..3 {
                if v[k] < b[k].0 {
                    b[k].0 = v[k];
                    b[k].1 = p;
                }
                if v[k] > b[k].2 {
                    b[k].2 = v[k];
                    b[k].3 = p;
                }
            }
        }
        self.j_box = Some(b);
        self.nj = x.len();
        Ok(report)
    }

    /// j-particles set.
    pub fn nj(&self) -> usize {
        self.nj
    }

    /// Forces and potentials on the i-particles at `x` from the j-set, with softening
    /// `eps`. Any number of i-particles (split over the pipelines and boards).
    pub fn forces(&mut self, x: &[[f64; 3]], eps: &Softening) -> Result<Forces> {
        let r = self.range_or_err()?;
        if self.j_box.is_none() && self.nj == 0 {
            // No j-set yet is zero forces only if the caller set none on purpose.
            return Err(Error::BadRequest {
                reason: "no j-particles: call set_j (g5_set_xmj) first".into(),
            });
        }
        let pos = self.positions("i", x)?;
        let eps2 = match eps {
            Softening::All(e) => {
                if !(e.is_finite() && *e >= 0.0) {
                    return Err(Error::BadRequest {
                        reason: format!("softening eps = {e}: give a finite eps >= 0"),
                    });
                }
                vec![e * e]
            }
            Softening::PerParticle(v) | Softening::Squared(v) => {
                let squared = matches!(eps, Softening::Squared(_));
                if v.len() != x.len() {
                    return Err(Error::BadRequest {
                        reason: format!(
                            "{} softenings for {} i-particles: give one per particle",
                            v.len(),
                            x.len()
                        ),
                    });
                }
                let mut out = Vec::with_capacity(v.len());
                for (p, e) in v.iter().enumerate() {
                    if !(e.is_finite() && *e >= 0.0) {
                        let what = if squared { "eps^2" } else { "eps" };
                        return Err(input(
                            "i",
                            p,
                            format!("{what} = {e}"),
                            "give a finite softening >= 0",
                        ));
                    }
                    out.push(if squared { *e } else { e * e });
                }
                out
            }
        };
        // Separations of half the range or more wrap in the fixed-point difference.
        if self.window != Window::None
            && let Some(b) = self.j_box
        {
            let half = 0.5 * (r.xmax - r.xmin);
            for (p, v) in x.iter().enumerate() {
                for k in 0..3 {
                    let (d, q) = if v[k] - b[k].0 >= b[k].2 - v[k] {
                        (v[k] - b[k].0, b[k].1)
                    } else {
                        (b[k].2 - v[k], b[k].3)
                    };
                    if d >= half {
                        return Err(input(
                            "i",
                            p,
                            format!(
                                "its separation from j-particle {q} along axis {k} is {d}, at \
                                 least half the range {}",
                                r.xmax - r.xmin
                            ),
                            "widen the range (set_range) to more than twice the largest separation",
                        ));
                    }
                }
            }
        }
        let i = HostArrays::new(x.len()).with("x", pos).with("eps2", eps2);
        let out = self.backend.run_i(&i).map_err(|e| name_particle(e, "i"))?;
        let a = out.values.get("a").ok_or_else(|| Error::BadRequest {
            reason: "the pipeline returned no `a`".into(),
        })?;
        Ok(Forces {
            a: a.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
            p: out.values.get("p").cloned(),
        })
    }
}

/// A conversion error of the emulator as an [`Error::Input`] naming the particle.
fn name_particle(e: Error, role: &'static str) -> Error {
    match e {
        Error::Emu(b) => match *b {
            EmuError::Convert {
                host,
                particle,
                value,
                source,
                ..
            } => {
                let hint = if host == "m" {
                    "the mass is outside the pipeline's logarithmic field: set mmin \
                     (set_range) nearer the masses"
                } else if host.starts_with("eps") {
                    "the softening does not fit the pipeline's format at this range"
                } else {
                    "widen the range (set_range)"
                };
                input(role, particle, format!("{host} = {value}: {source}"), hint)
            }
            other => Error::Emu(Box::new(other)),
        },
        other => other,
    }
}
