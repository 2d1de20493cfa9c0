//! Gravity for the scenes: a shipped gravity pipeline on the bit-exact emulator, or float64
//! on the host.
//!
//! The scenes call the emulator directly (the board's arithmetic, bit for bit, without the
//! register protocol): a whole-simulation study needs the pipeline's numbers, not the bus.
//! `a_i = sum_j m_j (x_j - x_i) / (r^2 + eps^2)^(3/2)` (G = 1); the potential is returned
//! as the physical (negative) value without the self term.

use std::collections::BTreeMap;

use pgr::emu::{Emulator, Evaluator, HostArrays};
use progrape_bitstreams::shipped::pgdl_dir;

/// Where the forces come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Precision {
    /// `gravity_g5`: GRAPE-5 arithmetic (32-bit fixed-point positions, 17-bit logarithms).
    G5,
    /// `gravity_lns17`: PGR's own LNS17 gravity pipeline.
    Lns17,
    /// `gravity_f32`: single-precision float pipeline.
    F32,
    /// float64 on the host.
    F64,
}

impl Precision {
    /// Every precision, narrowest first.
    pub const ALL: [Precision; 4] = [
        Precision::G5,
        Precision::Lns17,
        Precision::F32,
        Precision::F64,
    ];

    /// The name used on the command line and in tables.
    pub fn name(self) -> &'static str {
        match self {
            Precision::G5 => "gravity_g5",
            Precision::Lns17 => "gravity_lns17",
            Precision::F32 => "gravity_f32",
            Precision::F64 => "f64",
        }
    }

    /// Parses a name of [`Precision::name`] (or `g5`, `lns17`, `f32`).
    pub fn parse(s: &str) -> Result<Precision, String> {
        Ok(match s {
            "gravity_g5" | "g5" => Precision::G5,
            "gravity_lns17" | "lns17" => Precision::Lns17,
            "gravity_f32" | "f32" => Precision::F32,
            "f64" | "native" => Precision::F64,
            other => {
                return Err(format!(
                    "unknown precision `{other}`: give g5, lns17, f32 or f64"
                ));
            }
        })
    }
}

/// A gravity calculator: the pipeline and its host parameters.
pub struct Gravity {
    precision: Precision,
    emu: Option<Emulator>,
    params: BTreeMap<String, f64>,
    /// Threads (0: all cores).
    pub threads: usize,
    /// Softening length.
    pub eps: f64,
    /// The range: separations must stay below half of it.
    pub xsize: f64,
}

/// Forces and potentials of one evaluation.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Forces {
    /// Accelerations.
    pub a: Vec<[f64; 3]>,
    /// Potentials (negative, self term removed); empty when the pipeline has none
    /// (`gravity_lns17` and `gravity_f32` compute forces only).
    pub phi: Vec<f64>,
}

impl Gravity {
    /// A calculator for `precision`, softening `eps`, range `xsize` (the pipeline maps
    /// positions to 32-bit fixed point over it) and the smallest mass `mmin`.
    pub fn new(precision: Precision, eps: f64, xsize: f64, mmin: f64) -> Result<Gravity, String> {
        let (emu, params) = if precision == Precision::F64 {
            (None, BTreeMap::new())
        } else {
            let path = pgdl_dir().join(format!("{}.pgdl", precision.name()));
            let p = pgr::pgdl::parse_file(&path).map_err(|e| format!("{}: {e}", path.display()))?;
            let emu = Emulator::new(&p).map_err(|e| e.to_string())?;
            // Each pipeline names its range as its PGDL does: xsize (g5), xmin/xmax (lns17).
            let has = |name: &str| {
                emu.pipeline()
                    .interface
                    .params
                    .iter()
                    .any(|(n, _)| n == name)
            };
            let mut over = Vec::new();
            if has("xsize") {
                over.push(("xsize".to_string(), xsize));
            }
            if has("xmin") && has("xmax") {
                over.push(("xmin".to_string(), -xsize / 2.0));
                over.push(("xmax".to_string(), xsize / 2.0));
            }
            if has("mmin") {
                over.push(("mmin".to_string(), mmin));
            }
            let params = emu.params(&over).map_err(|e| e.to_string())?;
            (Some(emu), params)
        };
        Ok(Gravity {
            precision,
            emu,
            params,
            threads: 0,
            eps,
            xsize,
        })
    }

    /// The precision.
    pub fn precision(&self) -> Precision {
        self.precision
    }

    /// Forces on every particle from all the others (and itself: the softened self term
    /// is removed from the potential).
    pub fn forces(&self, x: &[[f64; 3]], m: &[f64]) -> Result<Forces, String> {
        let n = m.len();
        let flat: Vec<f64> = x.iter().flatten().copied().collect();
        for (p, xi) in x.iter().enumerate() {
            if xi
                .iter()
                .any(|c| !c.is_finite() || c.abs() >= self.xsize / 4.0)
            {
                return Err(format!(
                    "particle {p} at {xi:?} left the range (|x| < xsize/4 = {} keeps every \
                     separation under xsize/2): give a larger --xsize",
                    self.xsize / 4.0
                ));
            }
        }
        let mut out = Forces {
            a: vec![[0.0; 3]; n],
            phi: vec![0.0; n],
        };
        let eps2 = self.eps * self.eps;
        let i = HostArrays::new(n)
            .with("x", flat.clone())
            .with("eps2", vec![eps2]);
        let j = HostArrays::new(n).with("x", flat).with("m", m.to_vec());
        let host = match &self.emu {
            None => {
                progrape::reference::gravity(&i, &j, self.threads).map_err(|e| e.to_string())?
            }
            Some(emu) => {
                let ev = Evaluator::Fast {
                    threads: self.threads,
                    block: 0,
                };
                emu.run(&i, &j, &self.params, ev)
                    .map_err(|e| e.to_string())?
                    .host
            }
        };
        fill(&mut out, &host, m, self.eps);
        Ok(out)
    }
}

/// Host results (`a`, and `p` positive with the self term where the pipeline has it) to
/// [`Forces`].
fn fill(out: &mut Forces, r: &HostArrays, m: &[f64], eps: f64) {
    let a = &r.values["a"];
    for (k, o) in out.a.iter_mut().enumerate() {
        *o = [a[3 * k], a[3 * k + 1], a[3 * k + 2]];
    }
    match r.values.get("p") {
        Some(p) => {
            for (k, ph) in out.phi.iter_mut().enumerate() {
                *ph = -(p[k] - m[k] / eps);
            }
        }
        None => out.phi.clear(),
    }
}
