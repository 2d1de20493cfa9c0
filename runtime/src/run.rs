//! One force calculation `F_i = sum_j f(X_i, X_j)` on the board: [`Session::run`].
//!
//! The host converts i and j once (the emulator's own conversion, [`HostCodec`]) and
//! refuses fixed-point differences that would wrap around
//! ([`pgr::emu::Emulator::check_differences`]). For each j chunk of at most the j-memory's depth the
//! chunk goes into the j-memory of all four chips (one broadcast), then the i-particles
//! run in batches of `4 x slots` (slots = pipelines x virtual pipelines per chip): chip
//! 0's slots first, then chip 1's; each batch's results come back in one DMA block. The
//! board's accumulators restart with each j-memory load, so the host sums the chunks:
//! [`accumulate`] adds fixed-point accumulators as the board does, modulo `2^width` on
//! the words (so that the sum is the one a j-memory of any depth would give), and every
//! other accumulator in `f64` on the decoded values.

use std::ops::Range;
use std::sync::{Arc, Mutex, PoisonError};

use pgr::emu::pack::HostCodec;
use pgr::emu::{DeviceWords, Evaluator, Extremes, HostArrays};
use pgr::format::Format;
use pgr::ir::Role;
use progrape_driver::regs::NCHIP;

use crate::error::{Error, Result};
use crate::session::Session;

/// The results of one force calculation per j chunk: the accumulator words and their
/// host values for every i-particle.
#[derive(Debug, Clone, PartialEq)]
pub struct ChunkResults {
    /// Accumulator words, one entry per j chunk.
    pub words: Vec<DeviceWords>,
    /// The same decoded to host values.
    pub host: Vec<HostArrays>,
}

/// The j chunks of `nj` j-particles at most `chunk` long (`chunk` > 0).
pub fn chunks(nj: usize, chunk: usize) -> Vec<Range<usize>> {
    let chunk = chunk.max(1);
    (0..nj.div_ceil(chunk))
        .map(|k| k * chunk..((k + 1) * chunk).min(nj))
        .collect()
}

/// The host arrays of `role` restricted to particles `range` (one-for-all values such as
/// `eps2` stay as they are).
pub fn slice_host(
    codec: &HostCodec,
    role: Role,
    data: &HostArrays,
    range: Range<usize>,
) -> Result<HostArrays> {
    let mut out = HostArrays::new(range.len());
    for (name, len, per_particle) in codec.emulator().host_vars(role) {
        let len = len as usize;
        let vals = data.values.get(&name).ok_or_else(|| Error::BadRequest {
            reason: format!("the {role:?} arrays have no `{name}`"),
        })?;
        let v = if !per_particle && vals.len() == len {
            vals.clone()
        } else {
            vals.get(range.start * len..range.end * len)
                .ok_or_else(|| Error::BadRequest {
                    reason: format!(
                        "`{name}` holds {} values, {} particles of {len} need {}",
                        vals.len(),
                        data.n,
                        data.n * len
                    ),
                })?
                .to_vec()
        };
        out.values.insert(name, v);
    }
    Ok(out)
}

/// The per-chunk results summed over the chunks for `n` i-particles, as the host library
/// does when j does not fit one j-memory (see the module text). No chunk at all (no
/// j-particle) gives the accumulators' initial value, zero.
pub fn accumulate(codec: &HostCodec, n: usize, r: &ChunkResults) -> Result<HostArrays> {
    let emu = codec.emulator();
    let per = emu.per_particle(Role::Result);
    let iface = &emu.pipeline().interface;
    // Per result element: the fixed-point width, or None (summed in f64).
    let mut fix_width = Vec::with_capacity(per);
    let mut f64_vars = Vec::new();
    for v in iface.vars.iter().filter(|v| v.role == Role::Result) {
        let w = match v.format {
            Format::Fix(f) => Some(f.bits()),
            _ => {
                f64_vars.push(v.host.trim_end_matches("[]").to_string());
                None
            }
        };
        fix_width.extend(std::iter::repeat_n(w, v.len as usize));
    }
    let mut sum = DeviceWords {
        n,
        per_particle: per,
        words: vec![0u128; n * per],
    };
    for (k, c) in r.words.iter().enumerate() {
        if c.n != n || c.per_particle != per || c.words.len() != n * per {
            return Err(Error::BadRequest {
                reason: format!(
                    "chunk {k} has {} particles of {} words, expected {n} of {per}",
                    c.n, c.per_particle
                ),
            });
        }
        for (s, (w, width)) in sum
            .words
            .iter_mut()
            .zip(c.words.iter().zip(fix_width.iter().cycle()))
        {
            if let Some(b) = width {
                let mask = if *b >= 128 {
                    u128::MAX
                } else {
                    (1u128 << b) - 1
                };
                *s = s.wrapping_add(*w) & mask;
            }
        }
    }
    let mut out = emu.decode(&sum, codec.params())?;
    for name in f64_vars {
        let Some(total) = out.values.get_mut(&name) else {
            continue;
        };
        for h in &r.host {
            if let Some(v) = h.values.get(&name) {
                for (t, x) in total.iter_mut().zip(v) {
                    *t += x;
                }
            }
        }
    }
    Ok(out)
}

/// The computation of [`Session::run_chunks`] by calling the emulator directly on the
/// host data, chunk by chunk of j (with its own host conversion), for comparisons.
pub fn run_direct(
    codec: &HostCodec,
    i: &HostArrays,
    j: &HostArrays,
    chunk: usize,
    evaluator: Evaluator,
) -> Result<ChunkResults> {
    if chunk == 0 {
        return Err(Error::BadRequest {
            reason: "a j chunk of 0 particles".into(),
        });
    }
    let mut out = ChunkResults {
        words: Vec::new(),
        host: Vec::new(),
    };
    let emu = codec.emulator();
    for r in chunks(j.n, chunk) {
        let js = slice_host(codec, Role::J, j, r)?;
        let o = emu.run(i, &js, codec.params(), evaluator)?;
        out.words.push(o.words);
        out.host.push(o.host);
    }
    Ok(out)
}

/// A j-set converted for the board once ([`Session::prepare_j`]): the extremes of its
/// fixed-point inputs (for the wrap-around check of every run) and the j-memory words, in chunks of at most the
/// j-memory's depth. Cheap to clone (shared), so several boards load the same conversion.
///
/// When the last clone is dropped (a new j-set replaced it), its words' buffer goes back
/// to the session that prepared it, whose next [`Session::prepare_j`] converts into it: a
/// simulation loading j every step (GRAPE's `set_xmj`) allocates, and page-faults, its
/// j-memory words only in the first two steps.
#[derive(Debug, Clone)]
pub struct JSet {
    inner: Arc<JInner>,
}

/// The words' buffer of the last j-set dropped, kept for the session's next j-load (at
/// most one, the largest; empty at first).
#[derive(Debug, Default)]
pub(crate) struct Spare(Mutex<Vec<u32>>);

impl Spare {
    /// The kept buffer (empty if none).
    fn take(&self) -> Vec<u32> {
        std::mem::take(&mut *self.0.lock().unwrap_or_else(PoisonError::into_inner))
    }

    /// Keeps `words`' buffer if it is larger than the one kept.
    fn give(&self, words: &mut Vec<u32>) {
        let mut kept = self.0.lock().unwrap_or_else(PoisonError::into_inner);
        if words.capacity() > kept.capacity() {
            *kept = std::mem::take(words);
        }
    }
}

#[derive(Debug)]
struct JInner {
    n: usize,
    ext: Extremes,
    words: Vec<u32>,
    jwords: usize,
    chunks: Vec<Range<usize>>,
    /// Where the words' buffer goes when the set is dropped.
    spare: Arc<Spare>,
}

impl Drop for JInner {
    fn drop(&mut self) {
        self.spare.give(&mut self.words);
    }
}

impl JSet {
    /// Number of j-particles.
    pub fn len(&self) -> usize {
        self.inner.n
    }

    /// Whether there is no j-particle.
    pub fn is_empty(&self) -> bool {
        self.inner.n == 0
    }

    /// The j chunks, one j-memory load each.
    pub fn chunks(&self) -> &[Range<usize>] {
        &self.inner.chunks
    }

    /// What the wrap-around check of every run needs of the j-particles
    /// ([`pgr::emu::Emulator::check_extremes`]).
    pub fn extremes(&self) -> &Extremes {
        &self.inner.ext
    }

    /// The j-memory words of every j-particle, particle after particle.
    pub fn words(&self) -> &[u32] {
        &self.inner.words
    }

    fn chunk_words(&self, k: usize) -> &[u32] {
        let r = &self.inner.chunks[k];
        &self.inner.words[r.start * self.inner.jwords..r.end * self.inner.jwords]
    }

    fn same(&self, other: &JSet) -> bool {
        Arc::ptr_eq(&self.inner, &other.inner)
    }
}

/// The j-set a session holds, and which of its chunks the j-memory of all four chips has.
#[derive(Debug, Clone)]
pub(crate) struct Resident {
    pub(crate) set: JSet,
    /// The chunk in the j-memory now (None: none, or unknown after an error).
    pub(crate) chunk: Option<usize>,
}

impl Session {
    fn check_count(&self, what: &'static str, n: usize) -> Result<()> {
        let max = self.options().max_particles;
        if n > max {
            return Err(Error::TooManyParticles {
                what,
                count: n,
                max,
                hint: "split the run, or raise OpenOptions::max_particles",
            });
        }
        Ok(())
    }

    /// Converts j-particles for the loaded pipeline (host conversion and packing, once),
    /// in chunks of at most `chunk` particles (at most the j-memory's depth). Touches
    /// neither the board nor the session's j-set.
    pub fn prepare_j(&self, j: &HostArrays, chunk: usize) -> Result<JSet> {
        self.check_count("j-particles", j.n)?;
        let g = self.geometry()?;
        if chunk == 0 {
            return Err(Error::BadRequest {
                reason: "a j chunk of 0 particles".into(),
            });
        }
        if chunk > g.jmem_depth() {
            return Err(Error::TooManyParticles {
                what: "j-particles per j-memory load",
                count: chunk,
                max: g.jmem_depth(),
                hint: "use chunks of at most the design's j-memory depth",
            });
        }
        let codec = self.codec()?;
        // The buffer of a j-set dropped before (see `JSet`), else a fresh one.
        let mut words = self.j_spare.take();
        match codec.encode_with_extremes_into(Role::J, j, &mut words) {
            Ok(ext) => Ok(JSet {
                inner: Arc::new(JInner {
                    n: j.n,
                    ext,
                    words,
                    jwords: g.jwords(),
                    chunks: chunks(j.n, chunk),
                    spare: Arc::clone(&self.j_spare),
                }),
            }),
            Err(e) => {
                self.j_spare.give(&mut words);
                Err(e.into())
            }
        }
    }

    /// Keeps `set` (from [`Session::prepare_j`] of this session or of another on the same
    /// pipeline and parameters) as the j-particles of the following runs. Its first chunk
    /// goes into the j-memory at the next run, and stays there for any number of runs
    /// until another j-set replaces it.
    pub fn use_j(&mut self, set: JSet) -> Result<()> {
        let g = self.geometry()?;
        if set.inner.jwords != g.jwords() {
            return Err(Error::BadRequest {
                reason: format!(
                    "a j-set of {} words per particle for a design of {}: prepare it for this pipeline",
                    set.inner.jwords,
                    g.jwords()
                ),
            });
        }
        if let Some(r) = &self.resident
            && r.set.same(&set)
        {
            return Ok(());
        }
        self.resident = Some(Resident { set, chunk: None });
        Ok(())
    }

    /// Converts `j` and keeps it as the j-particles of the following runs (GRAPE's
    /// `set_xmj`), in chunks of the j-memory's depth. On error the previous j-set stays.
    pub fn set_j(&mut self, j: &HostArrays) -> Result<()> {
        let depth = self.geometry()?.jmem_depth();
        let set = self.prepare_j(j, depth)?;
        self.use_j(set)
    }

    /// The j-set of the following runs, if any.
    pub fn j_set(&self) -> Option<&JSet> {
        self.resident.as_ref().map(|r| &r.set)
    }

    /// `F_i = sum_j f(X_i, X_j)` on the board for the loaded pipeline, j in chunks of
    /// the j-memory, summed on the host ([`accumulate`]). Results are keyed by their host
    /// names (`a`, `p`, `rho`, ...).
    pub fn run(&mut self, i: &HostArrays, j: &HostArrays) -> Result<HostArrays> {
        self.set_j(j)?;
        self.run_i(i)
    }

    /// As [`Session::run`] with j chunks of at most `chunk` particles (at most the
    /// j-memory's depth), returning every chunk's results.
    pub fn run_chunks(
        &mut self,
        i: &HostArrays,
        j: &HostArrays,
        chunk: usize,
    ) -> Result<ChunkResults> {
        self.check_count("i-particles", i.n)?;
        let set = self.prepare_j(j, chunk)?;
        self.use_j(set)?;
        self.run_i_chunks(i)
    }

    /// The forces on `i` from the j-set kept by [`Session::set_j`] (GRAPE's `set_xi`,
    /// `run`, `get_force`): j stays on the board between calls when it fits one j-memory.
    pub fn run_i(&mut self, i: &HostArrays) -> Result<HostArrays> {
        let r = self.run_i_chunks(i)?;
        accumulate(self.codec()?, i.n, &r)
    }

    /// As [`Session::run_i`], returning every chunk's results.
    pub fn run_i_chunks(&mut self, i: &HostArrays) -> Result<ChunkResults> {
        self.check_count("i-particles", i.n)?;
        self.geometry()?;
        let set = match &self.resident {
            Some(r) => r.set.clone(),
            None => {
                return Err(Error::BadRequest {
                    reason: "no j-particles: set them first (Session::set_j)".into(),
                });
            }
        };
        // The words into the last run's buffer (a simulation converts i every step), with
        // their extremes in the same pass.
        let mut i_words = std::mem::take(&mut self.i_spare);
        let r = self.run_words_i(&set, i, &mut i_words);
        self.i_spare = i_words;
        r
    }

    /// [`Session::run_i_chunks`] after the j-set check: `i` into `i_words`, then the run.
    fn run_words_i(
        &mut self,
        set: &JSet,
        i: &HostArrays,
        i_words: &mut Vec<u32>,
    ) -> Result<ChunkResults> {
        let codec = self.codec()?;
        let i_ext = codec.encode_with_extremes_into(Role::I, i, i_words)?;
        codec.emulator().check_extremes(&i_ext, set.extremes())?;
        let r = self.run_on_board(set, i_words, i.n);
        if r.is_err() {
            // The driver may have reset the board: load j again at the next run.
            if let Some(res) = self.resident.as_mut() {
                res.chunk = None;
            }
        }
        r
    }

    /// Writes the i-particles `batch` into the chips' slots (chip 0's first) and sets each
    /// chip's i count.
    fn write_batch(
        &mut self,
        batch: Range<usize>,
        i_words: &[u32],
        iw: usize,
        slots: usize,
    ) -> Result<()> {
        for c in 0..NCHIP {
            let lo = (batch.start + c * slots).min(batch.end);
            let hi = (lo + slots).min(batch.end);
            if hi > lo {
                self.board.write_i(c, 0, &i_words[lo * iw..hi * iw])?;
            }
            self.board.set_ni(c, hi - lo)?;
        }
        Ok(())
    }

    fn run_on_board(&mut self, set: &JSet, i_words: &[u32], ni: usize) -> Result<ChunkResults> {
        let g = self.geometry()?;
        let (iw, fw, slots) = (g.iwords(), g.fwords(), g.slots());
        let mut out = ChunkResults {
            words: Vec::new(),
            host: Vec::new(),
        };
        let mut results = vec![0u64; NCHIP * slots * fw];
        let mut all = Vec::with_capacity(ni * fw);
        for (k, r) in set.chunks().iter().enumerate() {
            all.clear();
            if ni > 0 && self.resident.as_ref().and_then(|r| r.chunk) != Some(k) {
                if let Some(res) = self.resident.as_mut() {
                    res.chunk = None;
                }
                self.board.write_j(0xF, set.chunk_words(k))?;
                self.board.set_nj(0xF, r.len())?;
                if let Some(res) = self.resident.as_mut() {
                    res.chunk = Some(k);
                }
            }
            // Batches of at most 4 x slots i-particles. With overlap, batch k+1 is
            // written while batch k runs (the board latched batch k's i-registers and
            // counts at RUN); its results are read after its run, before the next RUN.
            let batches: Vec<Range<usize>> = (0..ni.div_ceil(NCHIP * slots))
                .map(|b| b * NCHIP * slots..((b + 1) * NCHIP * slots).min(ni))
                .collect();
            let overlap = self.options().overlap_pio;
            for (b, batch) in batches.iter().enumerate() {
                if b == 0 || !overlap {
                    self.write_batch(batch.clone(), i_words, iw, slots)?;
                }
                self.board.start_run()?;
                if overlap && let Some(next) = batches.get(b + 1) {
                    let w = self.write_batch(next.clone(), i_words, iw, slots);
                    if let Err(e) = w {
                        // A device error reset the pipelines (no run in flight); a
                        // refusal left the run going: end it before returning.
                        if self.board.run_in_progress() {
                            let _ = self.board.wait_run();
                        }
                        return Err(e);
                    }
                }
                self.board.wait_run()?;
                let n = self.board.read_results(&mut results)?;
                if n != batch.len() * fw {
                    return Err(Error::BadRequest {
                        reason: format!(
                            "the board returned {n} result words for {} i-particles of \
                             {fw} words: a driver bug, please report it",
                            batch.len()
                        ),
                    });
                }
                all.extend_from_slice(&results[..n]);
            }
            let codec = self.codec()?;
            out.words.push(codec.result_words(&all, ni)?);
            out.host.push(codec.decode(&all, ni)?);
        }
        Ok(out)
    }
}
