//! The next run computed in the background while the host goes on, as a board's pipelines
//! run beside the host ([`MockConfig::speculate`] with [`MockConfig::parallel_chips`]).
//!
//! When the host looks at the board with a run started and the next run's i-registers and
//! counts already written (it overlaps its writes with the run), the mock hands the next
//! run to a worker thread, with an engine of another chip of the same design lent for it,
//! and goes on with the run in flight. So two runs compute at once, one thread each, while
//! the host reads results and writes the run after: the two cores stay busy where one
//! engine call over two runs' i-particles left one of them waiting for the host between
//! calls. A `RUN` with exactly the inputs computed takes the background run as its own
//! (its results land when the host next looks); any other `RUN` discards it. What the host
//! can read is the same either way (`runtime/tests/mock_ahead.rs`).
//!
//! An engine lent to a worker is replaced by a stand-in ([`Lent`]) until it comes back:
//! everything that needs a chip's engine for something else (configuration, a pipeline
//! reset) first takes the background run home ([`State::park_spec`],
//! [`State::drop_spec`]).

use std::sync::mpsc::{self, Receiver, Sender};

use progrape_iface::ChipGeometry;

use super::*;

/// One chip's part of a run computed in the background, owned by the worker.
pub(super) struct OwnedJob {
    chip: usize,
    geometry: ChipGeometry,
    ni: usize,
    nj: usize,
    i_words: Vec<u32>,
    jmem: Arc<Vec<u32>>,
    results: Vec<u64>,
}

/// What a worker computes: the jobs of one run on one lent engine.
struct Work {
    engine: Box<dyn Engine>,
    jobs: Vec<OwnedJob>,
    reply: Sender<Done>,
}

/// What comes back: the engine, the jobs with their results, one outcome per job.
struct Done {
    engine: Box<dyn Engine>,
    jobs: Vec<OwnedJob>,
    outcomes: Vec<Result<(), String>>,
}

/// A run computing in the background.
pub(super) struct Bg {
    /// The chip whose engine computes it.
    lender: usize,
    /// What it was computed from, per chip (every chip, `ni` 0 for an idle one), with
    /// the i-registers of the chip.
    keys: Vec<(SpecKey, Vec<u32>)>,
    done: Receiver<Done>,
}

/// The worker threads of one board: two (at most two runs compute at once), started at
/// the first background run; they end when the board is dropped (the channel closes).
#[derive(Default)]
pub(super) struct Workers {
    tx: Option<Sender<Work>>,
    /// The threads could not be started: compute in the foreground.
    failed: bool,
}

/// How many runs may compute at once: the run in flight and the next.
const WORKERS: usize = 2;

impl Workers {
    fn sender(&mut self) -> Option<&Sender<Work>> {
        if self.tx.is_none() && !self.failed {
            let (tx, rx) = mpsc::channel::<Work>();
            let rx = Arc::new(Mutex::new(rx));
            for k in 0..WORKERS {
                let rx = Arc::clone(&rx);
                let spawned = std::thread::Builder::new()
                    .name(format!("mock-chips-{k}"))
                    .spawn(move || work(&rx));
                if let Err(e) = spawned {
                    tracing::warn!(error = %e, "mock board: no background thread; runs compute in the foreground");
                    self.failed = true;
                    return None;
                }
            }
            self.tx = Some(tx);
        }
        self.tx.as_ref()
    }
}

/// A worker: takes runs until the board is gone.
fn work(rx: &Mutex<Receiver<Work>>) {
    loop {
        let next = match rx.lock() {
            Ok(r) => r.recv(),
            Err(_) => return,
        };
        let Ok(Work {
            mut engine,
            mut jobs,
            reply,
        }) = next
        else {
            return;
        };
        let outcomes = {
            let mut views: Vec<Job<'_>> = Vec::with_capacity(jobs.len());
            let mut outs: Vec<&mut [u64]> = Vec::with_capacity(jobs.len());
            for j in jobs.iter_mut() {
                let OwnedJob {
                    geometry,
                    ni,
                    nj,
                    i_words,
                    jmem,
                    results,
                    ..
                } = j;
                views.push(Job {
                    geometry: *geometry,
                    ni: *ni,
                    nj: *nj,
                    i_words,
                    j_words: &jmem[..*nj * geometry.jwords()],
                });
                outs.push(results.as_mut_slice());
            }
            engine_run::compute_batch(&mut engine, &views, &mut outs, true)
        };
        // The board may be gone (its receiver dropped): then so is everything here.
        let _ = reply.send(Done {
            engine,
            jobs,
            outcomes,
        });
    }
}

/// The stand-in for an engine lent to a worker. Nothing calls it (the board takes the run
/// home before it needs the engine), except after a worker was lost, when it fails.
pub(super) struct Lent {
    pub(super) batches: bool,
}

impl Engine for Lent {
    fn load(&mut self, _payload: &[u8]) -> Result<Identity, EngineError> {
        Err(EngineError::BadPayload {
            reason: "the chip's engine was lost with a background thread".to_string(),
        })
    }

    fn compute(&mut self, _job: &Job<'_>, _results: &mut [u64]) -> Result<(), EngineError> {
        Err(EngineError::Compute {
            reason: "the chip's engine was lost with a background thread".to_string(),
        })
    }

    fn batches(&self) -> bool {
        self.batches
    }
}

impl State {
    /// Whether runs may compute in the background here.
    fn background(&self) -> bool {
        self.cfg.speculate && self.cfg.parallel_chips && !self.workers.failed
    }

    /// The chips whose engines may compute a run of design `id` beside the host: of that
    /// design, batching, at home.
    pub(super) fn free_engines(&self, id: Identity) -> impl Iterator<Item = usize> + '_ {
        (0..NCHIP).filter(move |&c| {
            let chip = &self.chips[c];
            !chip.lent && chip.identity == Some(id) && chip.engine.batches()
        })
    }

    /// Whether the next run can go to the background now, with `need` engines free (the
    /// background run's, and one for a run computed in the foreground beside it).
    pub(super) fn can_launch(&self, need: usize) -> bool {
        if !self.background() || self.spec_bg.is_some() || self.spec_valid {
            return false;
        }
        match self.batch_of_run() {
            Some((_, id)) => self.next_run(id) && self.free_engines(id).count() >= need,
            None => false,
        }
    }

    /// Hands the next run, as the host has written it, to a worker (see the module text);
    /// call after [`State::can_launch`].
    pub(super) fn launch(&mut self) {
        let Some((_, id)) = self.batch_of_run() else {
            return;
        };
        let Some(lender) = self.free_engines(id).next() else {
            return;
        };
        let g = id.geometry;
        let mut keys = Vec::with_capacity(NCHIP);
        let mut jobs = Vec::with_capacity(NCHIP);
        // Chips filled alike share one j-memory (`engine_run::twin`).
        let mut seen: Vec<(u64, &Arc<Vec<u32>>)> = Vec::with_capacity(NCHIP);
        for (c, chip) in self.chips.iter().enumerate() {
            let n = chip.ni as usize;
            let i_words = chip.ireg[..n * g.iwords()].to_vec();
            keys.push((
                SpecKey {
                    ni: n,
                    nj: chip.nj,
                    jgen: chip.jgen,
                    identity: chip.identity,
                    error: None,
                },
                i_words.clone(),
            ));
            if n > 0 {
                jobs.push(OwnedJob {
                    chip: c,
                    geometry: g,
                    ni: n,
                    nj: chip.nj as usize,
                    i_words,
                    jmem: Arc::clone(engine_run::twin(&mut seen, chip.jgen, &chip.jmem)),
                    results: vec![0; n * g.fwords()],
                });
            }
        }
        let batches = self.chips[lender].engine.batches();
        let engine = std::mem::replace(&mut self.chips[lender].engine, Box::new(Lent { batches }));
        let (reply, done) = mpsc::channel();
        let sent = match self.workers.sender() {
            Some(tx) => tx.send(Work {
                engine,
                jobs,
                reply,
            }),
            None => {
                self.chips[lender].engine = engine;
                return;
            }
        };
        if let Err(mpsc::SendError(w)) = sent {
            // No worker takes it (they are gone): keep computing in the foreground.
            self.chips[lender].engine = w.engine;
            self.workers.failed = true;
            return;
        }
        self.chips[lender].lent = true;
        self.spec_bg = Some(Bg { lender, keys, done });
    }

    /// Waits for `bg` and gives the engine back: its jobs with their results and outcomes
    /// (every job failed if the worker was lost).
    fn join(&mut self, bg: &Bg) -> Vec<(OwnedJob, Result<(), String>)> {
        let chip = &mut self.chips[bg.lender];
        chip.lent = false;
        match bg.done.recv() {
            Ok(done) => {
                chip.engine = done.engine;
                done.jobs.into_iter().zip(done.outcomes).collect()
            }
            Err(_) => {
                tracing::error!(
                    chip = bg.lender,
                    "mock board: a background thread was lost with its engine"
                );
                Vec::new()
            }
        }
    }

    /// Whether `bg` was computed from the inputs of the run just started (every chip's
    /// count, i-registers, j-memory and design).
    fn hit(&self, bg: &Bg) -> bool {
        self.chips
            .iter()
            .zip(&bg.keys)
            .all(|(chip, (key, i))| chip.started_from(key, i))
    }

    /// At `RUN` (checks passed, `run_ni` set): whether the run computing in the background
    /// is this one; then it becomes the run's (its results land at the next look).
    pub(super) fn take_background(&mut self, cycles: u64) -> bool {
        let Some(bg) = self.spec_bg.take() else {
            return false;
        };
        if !self.hit(&bg) {
            self.runs_ahead_missed += 1;
            let _ = self.join(&bg);
            return false;
        }
        self.runs_ahead += 1;
        // The run's inputs, for telling the next run from it (`next_run`).
        for (chip, (key, i)) in self.chips.iter_mut().zip(&bg.keys) {
            chip.latched_i[..i.len()].copy_from_slice(i);
            debug_assert_eq!(key.ni, chip.run_ni);
        }
        self.running_bg = Some((cycles, bg));
        true
    }

    /// The run started from a background computation, finished: its results into the
    /// chips' results, the run's failed chips returned.
    pub(super) fn land_running(&mut self, bg: &Bg) -> Vec<(usize, String)> {
        let mut failed = Vec::new();
        let got = self.join(bg);
        if got.is_empty() {
            for (c, chip) in self.chips.iter().enumerate() {
                if chip.run_ni > 0 {
                    failed.push((c, "the background thread was lost".to_string()));
                }
            }
        }
        for (job, outcome) in got {
            let chip = &mut self.chips[job.chip];
            chip.results[..job.results.len()].copy_from_slice(&job.results);
            if let Err(e) = outcome {
                failed.push((job.chip, e));
            }
        }
        failed
    }

    /// Takes the run computing in the background home, as a run computed ahead
    /// (`Chip::spec`), so that a `RUN` with its inputs still takes it.
    pub(super) fn park_spec(&mut self) {
        let Some(bg) = self.spec_bg.take() else {
            return;
        };
        let got = self.join(&bg);
        let lost = got.is_empty();
        for (chip, (key, i)) in self.chips.iter_mut().zip(bg.keys) {
            chip.spec_i[..i.len()].copy_from_slice(&i);
            let mut key = key;
            if lost && key.ni > 0 {
                key.error = Some("the background thread was lost".to_string());
            }
            chip.spec = Some(key);
        }
        for (job, outcome) in got {
            let chip = &mut self.chips[job.chip];
            chip.spec_results[..job.results.len()].copy_from_slice(&job.results);
            if let (Err(e), Some(key)) = (outcome, chip.spec.as_mut()) {
                key.error = Some(e);
            }
        }
        self.spec_valid = true;
    }

    /// Forgets the run computing in the background (a pipeline reset), its engine home.
    pub(super) fn drop_spec(&mut self) {
        if let Some(bg) = self.spec_bg.take() {
            let _ = self.join(&bg);
        }
        if let Some((_, bg)) = self.running_bg.take() {
            let _ = self.join(&bg);
        }
    }
}
