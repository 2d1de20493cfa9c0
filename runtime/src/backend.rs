//! Backends behind one API, chosen by a [`DeviceSpec`]: [`Backend`], [`open`].
//!
//! A backend computes `F_i = sum_j f(X_i, X_j)` for one loaded pipeline, GRAPE style: the
//! j-particles are set once ([`Backend::set_j`]: converted once, and on a board kept in
//! the j-memory) and serve any number of i batches ([`Backend::run_i`]) until replaced.
//!
//! - [`Boards`] (`auto`, `mock`, `mock:K`, `vfio:ADDR,...`): one [`Session`] per board; i
//!   split over the boards, which compute side by side (one thread each); the j-set is
//!   converted once and loaded into every board. The forces equal one board's bit for bit
//!   (each i-particle's sum is the same chunks in the same order).
//! - [`EmulatorBackend`] (`emulator`): the emulator called directly on the converted words,
//!   j in chunks of the design's j-memory depth and summed as the board sums them, so its
//!   bits equal the board's.
//! - [`NativeBackend`] (`native`): host kernels of the physics the pipelines approximate,
//!   not their bits, multithreaded: gravity on [`pgr::native::mixed`] (Phantom-GRAPE's
//!   scheme, `f32` pairs and `f64` sums), SPH on the `f64` kernels of [`crate::reference`].
//!
//! The typed gravity API and the C ABI sit on this trait; an SPH API goes beside the
//! gravity one on the same trait.

use std::path::Path;

use pgr::emu::pack::HostCodec;
use pgr::emu::{DeviceWords, Evaluator, HostArrays};
use pgr::ir::Role;
use progrape_bitstreams::Bitstream;
use progrape_driver::regs::{ChipGeometry, NCHIP};

use crate::error::{Error, Result};
use crate::reference;
use crate::run::{ChunkResults, accumulate, chunks, slice_host};
use crate::session::{
    MockOptions, OpenOptions, SHIPPED, Session, Target, design_of, shipped_bytes,
};
use crate::spec::DeviceSpec;

/// How [`open`] builds a backend.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct BackendOptions {
    /// Threads of the emulator, the native kernels and the mock chips, all together (0:
    /// all cores).
    pub threads: usize,
    /// The session options of board backends.
    pub session: OpenOptions,
}

fn cores(threads: usize) -> usize {
    if threads == 0 {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    } else {
        threads
    }
}

/// One force-calculation engine for one pipeline at a time (see the module text).
pub trait Backend: Send {
    /// What computes, for messages (`mock Bioler-3 x 2`, `emulator`, ...).
    fn describe(&self) -> String;
    /// Loads a shipped pipeline by name ([`SHIPPED`]) or a `.pgb` file by path. Forgets
    /// the j-set.
    fn load(&mut self, pipeline: &str) -> Result<()>;
    /// The loaded pipeline's name.
    fn pipeline_name(&self) -> Result<&str>;
    /// The loaded pipeline's host codec (interface, conversions, parameters).
    fn codec(&self) -> Result<&HostCodec>;
    /// Sets host parameters (`xsize`, `mmin`, ...): the pipeline's defaults with these
    /// applied. Forgets the j-set (converted at the old parameters).
    fn set_params(&mut self, params: &[(&str, f64)]) -> Result<()>;
    /// Sets the j-particles of the following runs. On error the previous j-set stays.
    fn set_j(&mut self, j: &HostArrays) -> Result<()>;
    /// The forces on `i` from the j-set, summed over all of it.
    fn run_i(&mut self, i: &HostArrays) -> Result<HostArrays>;
    /// i-particles computed at once (all boards' pipeline slots; for the host kernels, a
    /// nominal batch).
    fn pipelines(&self) -> Result<usize>;
    /// j-particles one j-memory holds (for the host kernels, the design's, so that
    /// callers see the same limits).
    fn jmem_depth(&self) -> Result<usize>;
    /// Boards (or 1).
    fn boards(&self) -> usize;
}

/// Opens the backend `spec` names.
pub fn open(spec: &DeviceSpec, opts: &BackendOptions) -> Result<Box<dyn Backend>> {
    Ok(match spec {
        DeviceSpec::Emulator => Box::new(EmulatorBackend::new(opts.threads)),
        DeviceSpec::Native => Box::new(NativeBackend::new(opts.threads)),
        DeviceSpec::NativeFast => {
            Box::new(NativeBackend::new(opts.threads).refine(pgr::native::mixed::Refine::Raw))
        }
        _ => Box::new(Boards::open(spec, opts)?),
    })
}

/// A container read from a shipped name or a path, with what the host side needs.
struct Container {
    name: String,
    codec: HostCodec,
    geometry: ChipGeometry,
}

fn read_container(pipeline: &str) -> Result<Container> {
    let bytes = if SHIPPED.contains(&pipeline) {
        shipped_bytes(pipeline)?
    } else {
        let path = Path::new(pipeline);
        if !(path.extension().is_some_and(|e| e == "pgb") && path.exists()) {
            return Err(Error::UnknownPipeline {
                name: pipeline.to_string(),
                known: SHIPPED.join(", "),
            });
        }
        std::fs::read(path).map_err(|source| Error::Read {
            path: path.to_path_buf(),
            source,
        })?
    };
    let bad = |reason: String| Error::BadContainer {
        what: pipeline.to_string(),
        reason,
    };
    let bs = Bitstream::parse(&bytes).map_err(|e| bad(e.to_string()))?;
    let p = bs
        .host_pipeline()
        .ok_or_else(|| bad("it has no host program (no `mock` payload, version 1)".into()))?
        .map_err(|e| bad(format!("its pipeline does not build: {e}")))?;
    Ok(Container {
        name: bs.name().to_string(),
        codec: HostCodec::new(&p)?,
        geometry: design_of(&bs)?.geometry,
    })
}

fn owned(params: &[(&str, f64)]) -> Vec<(String, f64)> {
    params.iter().map(|(k, v)| (k.to_string(), *v)).collect()
}

/// Host arrays of consecutive i ranges joined in order (every array per particle).
pub fn concat(parts: Vec<HostArrays>) -> HostArrays {
    let n = parts.iter().map(|p| p.n).sum();
    let mut out = HostArrays::new(n);
    for p in parts {
        for (k, v) in p.values {
            out.values.entry(k).or_default().extend(v);
        }
    }
    out
}

/// i split into `k` consecutive ranges as even as whole particles allow.
fn split(n: usize, k: usize) -> Vec<std::ops::Range<usize>> {
    let k = k.max(1);
    (0..k).map(|b| b * n / k..(b + 1) * n / k).collect()
}

/// Boards driven through the register protocol: real (VFIO) or mock, one [`Session`] each.
pub struct Boards {
    sessions: Vec<Session>,
    spec: DeviceSpec,
}

impl Boards {
    /// Opens the boards of `spec` (`auto`, `mock`, `mock:K`, `vfio:...`).
    pub fn open(spec: &DeviceSpec, opts: &BackendOptions) -> Result<Boards> {
        let mut so = opts.session.clone();
        let k = spec.boards();
        // The boards compute side by side, each mock board's chips in one emulator call
        // on its threads: share the cores among the boards.
        so.mock.threads = (cores(opts.threads) / k).max(1);
        let sessions = match spec {
            DeviceSpec::Auto => vec![Session::open_with(Target::Auto, &so)?],
            DeviceSpec::Mock { boards } => (0..*boards)
                .map(|_| Session::open_with(Target::Mock(so.mock.clone()), &so))
                .collect::<Result<Vec<_>>>()?,
            DeviceSpec::Vfio(list) => list
                .iter()
                .map(|a| Session::open_with(Target::Vfio(*a), &so))
                .collect::<Result<Vec<_>>>()?,
            DeviceSpec::Emulator | DeviceSpec::Native | DeviceSpec::NativeFast => {
                return Err(Error::BadRequest {
                    reason: format!("`{spec}` is not a board"),
                });
            }
        };
        Ok(Boards {
            sessions,
            spec: spec.clone(),
        })
    }

    /// The sessions, one per board.
    pub fn sessions(&mut self) -> &mut [Session] {
        &mut self.sessions
    }

    /// Mock options with `threads` per chip (for tests building boards by hand).
    pub fn mock_options(threads: usize) -> MockOptions {
        MockOptions {
            threads,
            ..MockOptions::default()
        }
    }

    fn first(&self) -> &Session {
        &self.sessions[0]
    }
}

impl Backend for Boards {
    fn describe(&self) -> String {
        let d = self.first().device().to_string();
        match self.sessions.len() {
            1 => d,
            k => format!("{k} x {d} ({})", self.spec),
        }
    }

    fn load(&mut self, pipeline: &str) -> Result<()> {
        for s in &mut self.sessions {
            s.load(pipeline)?;
        }
        Ok(())
    }

    fn pipeline_name(&self) -> Result<&str> {
        Ok(self.first().bitstream()?.name())
    }

    fn codec(&self) -> Result<&HostCodec> {
        self.first().codec()
    }

    fn set_params(&mut self, params: &[(&str, f64)]) -> Result<()> {
        // Checked on the first board; the others then cannot refuse.
        self.sessions[0].set_params(params)?;
        for s in &mut self.sessions[1..] {
            s.set_params(params)?;
        }
        Ok(())
    }

    fn set_j(&mut self, j: &HostArrays) -> Result<()> {
        let depth = self.first().geometry()?.jmem_depth();
        // Converted once, loaded into every board.
        let set = self.first().prepare_j(j, depth)?;
        for s in &mut self.sessions {
            s.use_j(set.clone())?;
        }
        Ok(())
    }

    fn run_i(&mut self, i: &HostArrays) -> Result<HostArrays> {
        if self.sessions.len() == 1 {
            return self.sessions[0].run_i(i);
        }
        let parts: Vec<HostArrays> = {
            let codec = self.first().codec()?;
            split(i.n, self.sessions.len())
                .into_iter()
                .map(|r| slice_host(codec, Role::I, i, r))
                .collect::<Result<_>>()?
        };
        let results: Vec<Result<HostArrays>> = std::thread::scope(|scope| {
            let handles: Vec<_> = self
                .sessions
                .iter_mut()
                .zip(&parts)
                .map(|(s, p)| scope.spawn(move || s.run_i(p)))
                .collect();
            handles
                .into_iter()
                .map(|h| {
                    h.join().unwrap_or_else(|_| {
                        Err(Error::BadRequest {
                            reason: "a board's thread panicked: a bug, please report it".into(),
                        })
                    })
                })
                .collect()
        });
        Ok(concat(results.into_iter().collect::<Result<Vec<_>>>()?))
    }

    fn pipelines(&self) -> Result<usize> {
        Ok(self.first().geometry()?.slots() * NCHIP * self.sessions.len())
    }

    fn jmem_depth(&self) -> Result<usize> {
        Ok(self.first().geometry()?.jmem_depth())
    }

    fn boards(&self) -> usize {
        self.sessions.len()
    }
}

/// The emulator called directly (no register protocol), bit for bit the board's results.
pub struct EmulatorBackend {
    threads: usize,
    loaded: Option<Container>,
    /// The j-set's device words, whole and in chunks of the j-memory's depth.
    j: Option<(DeviceWords, Vec<DeviceWords>)>,
}

impl EmulatorBackend {
    /// An emulator backend on `threads` threads (0: all cores).
    pub fn new(threads: usize) -> EmulatorBackend {
        EmulatorBackend {
            threads,
            loaded: None,
            j: None,
        }
    }

    fn loaded(&self) -> Result<&Container> {
        self.loaded.as_ref().ok_or(Error::NotLoaded)
    }
}

impl Backend for EmulatorBackend {
    fn describe(&self) -> String {
        format!("emulator ({} threads)", cores(self.threads))
    }

    fn load(&mut self, pipeline: &str) -> Result<()> {
        self.loaded = None;
        self.j = None;
        self.loaded = Some(read_container(pipeline)?);
        Ok(())
    }

    fn pipeline_name(&self) -> Result<&str> {
        Ok(&self.loaded()?.name)
    }

    fn codec(&self) -> Result<&HostCodec> {
        Ok(&self.loaded()?.codec)
    }

    fn set_params(&mut self, params: &[(&str, f64)]) -> Result<()> {
        let l = self.loaded.as_mut().ok_or(Error::NotLoaded)?;
        l.codec.set_params(&owned(params))?;
        self.j = None;
        Ok(())
    }

    fn set_j(&mut self, j: &HostArrays) -> Result<()> {
        let l = self.loaded()?;
        let emu = l.codec.emulator();
        let dev = emu.encode(Role::J, j, l.codec.params())?;
        let per = dev.per_particle;
        let parts = chunks(j.n, l.geometry.jmem_depth())
            .into_iter()
            .map(|r| DeviceWords {
                n: r.len(),
                per_particle: per,
                words: dev.words[r.start * per..r.end * per].to_vec(),
            })
            .collect();
        self.j = Some((dev, parts));
        Ok(())
    }

    fn run_i(&mut self, i: &HostArrays) -> Result<HostArrays> {
        let l = self.loaded()?;
        let (whole, parts) = self.j.as_ref().ok_or_else(|| Error::BadRequest {
            reason: "no j-particles: set them first".into(),
        })?;
        let (codec, emu) = (&l.codec, l.codec.emulator());
        let i_dev = emu.encode(Role::I, i, codec.params())?;
        emu.check_differences(&i_dev, whole)?;
        let eval = Evaluator::Fast {
            threads: self.threads,
            block: 0,
        };
        let mut r = ChunkResults {
            words: Vec::new(),
            host: Vec::new(),
        };
        for part in parts {
            let w = emu.run_words(&i_dev, part, eval)?;
            r.host.push(emu.decode(&w, codec.params())?);
            r.words.push(w);
        }
        accumulate(codec, i.n, &r)
    }

    fn pipelines(&self) -> Result<usize> {
        Ok(self.loaded()?.geometry.slots() * NCHIP)
    }

    fn jmem_depth(&self) -> Result<usize> {
        Ok(self.loaded()?.geometry.jmem_depth())
    }

    fn boards(&self) -> usize {
        1
    }
}

/// Host kernels of the shipped pipelines' physics: gravity on [`pgr::native::mixed`]
/// (`f32` pairs with the processor's refined rsqrt, `f64` sums, Phantom-GRAPE's scheme),
/// SPH on the `f64` kernels of [`crate::reference`]; i split over threads.
pub struct NativeBackend {
    threads: usize,
    refine: pgr::native::mixed::Refine,
    loaded: Option<Container>,
    j: Option<NativeJ>,
}

/// A j-set of the native backend.
enum NativeJ {
    /// Gravity: prepared once for the kernel.
    Gravity(pgr::native::mixed::JSet),
    /// The other pipelines: the host arrays.
    Host(HostArrays),
}

/// Whether `name` is one of the gravity pipelines (their physics is the same).
fn is_gravity(name: &str) -> bool {
    matches!(
        name,
        "gravity_g5" | "gravity_g5u" | "gravity_lns17" | "gravity_f32"
    )
}

fn mixed_error(e: pgr::native::mixed::MixedError) -> Error {
    Error::BadRequest {
        reason: e.to_string(),
    }
}

/// An input array of `i` of `width` values per particle, or `width` for all.
fn host_input<'a>(i: &'a HostArrays, name: &str, width: usize, all: bool) -> Result<&'a [f64]> {
    let v = i.values.get(name).ok_or_else(|| Error::BadRequest {
        reason: format!("the native gravity needs the array `{name}`"),
    })?;
    if v.len() == width * i.n || (all && v.len() == width) {
        Ok(v)
    } else {
        Err(Error::BadRequest {
            reason: format!(
                "`{name}` holds {} values, {} particles need {}",
                v.len(),
                i.n,
                width * i.n
            ),
        })
    }
}

/// Gravity of the native backend: `a` and `p` on `i` (`x`, `eps2`) from `j`, i split into
/// blocks of whole kernel steps over `threads` threads (0: all cores).
fn native_gravity(
    refine: pgr::native::mixed::Refine,
    j: &pgr::native::mixed::JSet,
    i: &HostArrays,
    threads: usize,
) -> Result<HostArrays> {
    use pgr::native::mixed::{IBLOCK, gravity};
    let x = host_input(i, "x", 3, false)?;
    let e2 = host_input(i, "eps2", 1, true)?;
    let n = i.n;
    let (mut a, mut p) = (vec![0.0; 3 * n], vec![0.0; n]);
    let steps = n.div_ceil(IBLOCK);
    let t = cores(threads).clamp(1, steps.max(1));
    let per = steps.div_ceil(t).max(1) * IBLOCK;
    let results: Vec<std::result::Result<(), pgr::native::mixed::MixedError>> =
        std::thread::scope(|s| {
            let handles: Vec<_> = a
                .chunks_mut(3 * per)
                .zip(p.chunks_mut(per))
                .enumerate()
                .map(|(k, (ac, pc))| {
                    let lo = k * per;
                    let hi = lo + pc.len();
                    let xs = &x[3 * lo..3 * hi];
                    let es = if e2.len() == 1 { e2 } else { &e2[lo..hi] };
                    s.spawn(move || gravity(refine, j, xs, es, ac, pc))
                })
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().expect("a native gravity thread panicked"))
                .collect()
        });
    for (k, r) in results.into_iter().enumerate() {
        // Name the particle in the caller's numbering.
        r.map_err(|e| match e {
            pgr::native::mixed::MixedError::NotFinite {
                role: "i",
                index,
                what,
                value,
            } => mixed_error(pgr::native::mixed::MixedError::NotFinite {
                role: "i",
                index: index + k * per,
                what,
                value,
            }),
            pgr::native::mixed::MixedError::NegativeEps2 { index, value } => {
                mixed_error(pgr::native::mixed::MixedError::NegativeEps2 {
                    index: if e2.len() == 1 { 0 } else { index + k * per },
                    value,
                })
            }
            e => mixed_error(e),
        })?;
    }
    Ok(HostArrays::new(n).with("a", a).with("p", p))
}

impl NativeBackend {
    /// A native backend on `threads` threads (0: all cores).
    pub fn new(threads: usize) -> NativeBackend {
        NativeBackend {
            threads,
            refine: pgr::native::mixed::Refine::Newton,
            loaded: None,
            j: None,
        }
    }

    /// The gravity kernel's refinement of the rsqrt seed (default [`Refine::Newton`]).
    ///
    /// [`Refine::Newton`]: pgr::native::mixed::Refine::Newton
    pub fn refine(mut self, refine: pgr::native::mixed::Refine) -> NativeBackend {
        self.refine = refine;
        self
    }

    fn loaded(&self) -> Result<&Container> {
        self.loaded.as_ref().ok_or(Error::NotLoaded)
    }
}

impl Backend for NativeBackend {
    fn describe(&self) -> String {
        format!(
            "native host kernels ({} threads, gravity rsqrt {:?})",
            cores(self.threads),
            self.refine
        )
    }

    fn load(&mut self, pipeline: &str) -> Result<()> {
        self.loaded = None;
        self.j = None;
        let c = read_container(pipeline)?;
        let empty = HostArrays::new(0);
        if reference::for_pipeline(&c.name, &empty, &empty, 1).is_none() {
            return Err(Error::WrongPipeline {
                name: c.name,
                reason: "the native backend has float64 kernels of the shipped pipelines only: \
                         use the emulator or a board for it"
                    .into(),
            });
        }
        self.loaded = Some(c);
        Ok(())
    }

    fn pipeline_name(&self) -> Result<&str> {
        Ok(&self.loaded()?.name)
    }

    fn codec(&self) -> Result<&HostCodec> {
        Ok(&self.loaded()?.codec)
    }

    fn set_params(&mut self, params: &[(&str, f64)]) -> Result<()> {
        let l = self.loaded.as_mut().ok_or(Error::NotLoaded)?;
        l.codec.set_params(&owned(params))?;
        Ok(())
    }

    fn set_j(&mut self, j: &HostArrays) -> Result<()> {
        let l = self.loaded()?;
        self.j = Some(if is_gravity(&l.name) {
            let x = host_input(j, "x", 3, false)?;
            let m = host_input(j, "m", 1, false)?;
            NativeJ::Gravity(pgr::native::mixed::JSet::new(x, m).map_err(mixed_error)?)
        } else {
            NativeJ::Host(j.clone())
        });
        Ok(())
    }

    fn run_i(&mut self, i: &HostArrays) -> Result<HostArrays> {
        let l = self.loaded()?;
        let j = self.j.as_ref().ok_or_else(|| Error::BadRequest {
            reason: "no j-particles: set them first".into(),
        })?;
        match j {
            NativeJ::Gravity(j) => native_gravity(self.refine, j, i, self.threads),
            NativeJ::Host(j) => reference::for_pipeline(&l.name, i, j, self.threads)
                .unwrap_or_else(|| {
                    Err(Error::WrongPipeline {
                        name: l.name.clone(),
                        reason: "no float64 kernel".into(),
                    })
                }),
        }
    }

    fn pipelines(&self) -> Result<usize> {
        Ok(self.loaded()?.geometry.slots() * NCHIP)
    }

    fn jmem_depth(&self) -> Result<usize> {
        Ok(self.loaded()?.geometry.jmem_depth())
    }

    fn boards(&self) -> usize {
        1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splits_cover_i_in_order() {
        for (n, k) in [(0, 3), (1, 3), (10, 3), (64, 4), (7, 1)] {
            let s = split(n, k);
            assert_eq!(s.len(), k);
            assert_eq!(s[0].start, 0);
            assert_eq!(s[k - 1].end, n);
            assert!(s.windows(2).all(|w| w[0].end == w[1].start));
            assert!(s.iter().all(|r| r.len() + 1 >= n / k));
        }
    }

    #[test]
    fn concat_joins_particles_in_order() {
        let a = HostArrays::new(1)
            .with("a", vec![1.0, 2.0, 3.0])
            .with("p", vec![4.0]);
        let b = HostArrays::new(2)
            .with("a", vec![5.0, 6.0, 7.0, 8.0, 9.0, 10.0])
            .with("p", vec![11.0, 12.0]);
        let c = concat(vec![a, HostArrays::new(0), b]);
        assert_eq!(c.n, 3);
        assert_eq!(
            c.values["a"],
            (1..=10)
                .filter(|&v| v != 4)
                .map(f64::from)
                .collect::<Vec<_>>()
        );
        assert_eq!(c.values["p"], vec![4.0, 11.0, 12.0]);
    }
}
