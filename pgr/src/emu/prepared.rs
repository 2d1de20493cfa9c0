//! A j-set prepared once for many i batches: [`PreparedJ`].
//!
//! [`Emulator::run_words`] does three things per call before its first pair: it checks
//! every word's width, plans the j-set (decodes every j word into the columns the fast
//! evaluator reads, `eval::plan` / `narrow::Narrow::new`), and allocates one workspace
//! per thread (fresh memory, page-faulted on first touch). For a board's j-memory, which
//! serves many runs of a few i-particles each (a chip's slots), that fixed cost is paid
//! again on every run. [`Emulator::prepare_j`] pays it once per j-set: it checks the j
//! words, plans them and keeps the plan with a pool of workspaces; then
//! [`Emulator::run_prepared`] runs any number of i batches over it, checking only the i
//! words, and takes its threads' workspaces from the pool (given back after the call,
//! so nothing is allocated per call once the pool holds one per thread).
//!
//! The results are those of [`Emulator::run_words`] on the same words with the same
//! evaluator, bit for bit: both go through the same plan and the same loops
//! (`eval::prepare_fast` / `eval::run_prepared`; `run_words` makes a plan per call and
//! no pool), and a workspace carries nothing from one i block to the next (it is reused
//! across blocks within a call already). `pgr/tests/emu_prepared.rs` checks it on every
//! shipped pipeline, random words, j counts 0 to 3000, several batch sizes, every SIMD
//! level the machine has and 1 or 2 threads. Runs are unchecked (no range report), as
//! `run_words`; a checked run goes through [`Emulator::run_words_checked`].
//!
//! With the fused path on (`fused::set_enabled`), its per-call setup (the j columns of
//! the generated kernel) is still made per call: it borrows the emulator, which a
//! prepared set must not, so that it can be kept beside it (the mock's chips do).

use std::sync::atomic::{AtomicU64, Ordering};

use super::eval::{self, FastJ, WsPool};
use super::{DeviceWords, EmuError, Emulator, Evaluator, role_name};
use crate::ir::Role;

/// A fresh emulator id (`Emulator::id`).
pub(super) fn next_id() -> u64 {
    static NEXT: AtomicU64 = AtomicU64::new(1);
    NEXT.fetch_add(1, Ordering::Relaxed)
}

/// A j-set checked and planned once ([`Emulator::prepare_j`]), with reusable workspaces:
/// run any number of i batches over it with [`Emulator::run_prepared`]. It belongs to the
/// emulator that made it (or a clone of it); another emulator refuses it.
pub struct PreparedJ {
    /// The id of the emulator that prepared it.
    emu: u64,
    /// The j words (the reference evaluator and the fused path read them).
    j: DeviceWords,
    evaluator: Evaluator,
    /// The fast evaluator's plan (`None` for the reference evaluator).
    fast: Option<FastJ>,
    /// Threads of the fast evaluator, resolved (0: all cores).
    threads: usize,
    /// One workspace per thread that ran, kept between calls.
    pool: WsPool,
}

impl std::fmt::Debug for PreparedJ {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PreparedJ")
            .field("nj", &self.j.n)
            .field("evaluator", &self.evaluator)
            .field("threads", &self.threads)
            .finish_non_exhaustive()
    }
}

impl PreparedJ {
    /// The j-particles of the set.
    pub fn nj(&self) -> usize {
        self.j.n
    }

    /// The evaluator it runs with.
    pub fn evaluator(&self) -> Evaluator {
        self.evaluator
    }

    /// The j words it was prepared from.
    pub fn j_words(&self) -> &DeviceWords {
        &self.j
    }
}

impl Emulator {
    /// Checks and plans the j words `j` once, for any number of
    /// [`Emulator::run_prepared`] calls with `evaluator`. Words of the wrong shape, or
    /// with bits above their variable's width, are refused as by
    /// [`Emulator::run_words`] ([`EmuError::Shape`]).
    pub fn prepare_j(&self, j: &DeviceWords, evaluator: Evaluator) -> Result<PreparedJ, EmuError> {
        self.check_words(j, Role::J)?;
        let (fast, threads) = match evaluator {
            Evaluator::Reference => (None, 1),
            Evaluator::Fast { threads, block } => {
                let (threads, block) = super::fast_settings(threads, block);
                (Some(eval::prepare_fast(self, j, block, false)), threads)
            }
        };
        Ok(PreparedJ {
            emu: self.id,
            j: j.clone(),
            evaluator,
            fast,
            threads,
            pool: WsPool::default(),
        })
    }

    /// The accumulator words of the i-particles `i` against the prepared j-set: exactly
    /// [`Emulator::run_words`] on `i` and the words `prepared` was made from, with its
    /// evaluator (no range checks). The i words are checked as `run_words` checks them; a
    /// set prepared by another emulator is refused ([`EmuError::Shape`]).
    pub fn run_prepared(
        &self,
        prepared: &PreparedJ,
        i: &DeviceWords,
    ) -> Result<DeviceWords, EmuError> {
        self.run_prepared_on(prepared, i, prepared.threads)
    }

    /// [`Emulator::run_prepared`] on `threads` threads of the fast evaluator for this
    /// call (0: all cores), whatever the set was prepared with: the plan does not depend
    /// on the thread count, and neither do the results (each i-particle is computed on
    /// its own). A caller running one set both ways (the mock board computing a run
    /// beside another on one thread) prepares it once.
    pub fn run_prepared_on(
        &self,
        prepared: &PreparedJ,
        i: &DeviceWords,
        threads: usize,
    ) -> Result<DeviceWords, EmuError> {
        if prepared.emu != self.id {
            return Err(EmuError::Shape(format!(
                "the prepared {} j-set was made by another emulator than this one of {}",
                role_name(Role::J),
                self.pipeline.name()
            )));
        }
        self.check_words(i, Role::I)?;
        let words = match &prepared.fast {
            None => eval::run_reference(self, i, &prepared.j, false).0,
            Some(fj) => {
                eval::run_prepared(
                    self,
                    fj,
                    i,
                    &prepared.j,
                    super::fast_settings(threads, 0).0,
                    Some(&prepared.pool),
                )?
                .0
            }
        };
        Ok(self.result_words(i.n, words))
    }
}
