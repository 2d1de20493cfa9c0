//! Shared by the end-to-end tests: a mock Bioler-3 whose chips compute with
//! [`PgrEngine`], driven by the runtime's [`Session`] exactly as a simulation would
//! (configure from a shipped `.pgb`, j-particles chunked to a j-memory, i-particles over
//! four chips and their pipeline slots, results by DMA: `progrape::run`), and the same
//! computation by calling the emulator directly (`progrape::run_direct`), for
//! bit-for-bit comparison. The board-driving code is the runtime's; these are helpers
//! around it.
#![allow(dead_code)]
// The runtime's and the driver's errors are large; these are tests.
#![allow(clippy::result_large_err)]

use pgr::emu::{Emulator, Evaluator, HostArrays};
use progrape::{OpenOptions, Session};
use progrape_bitstreams::Bitstream;
use progrape_driver::board::{Board, BoardOptions};
use progrape_driver::regs::ChipGeometry;
use progrape_mock::pgr_engine::{HostCodec, PgrEngine};
use progrape_mock::{MockBoard, MockConfig};

#[allow(unused_imports)]
pub use progrape::{ChunkResults, Error as RunError, SHIPPED};

/// The bytes of `bitstreams/<name>.pgb`.
pub fn shipped(name: &str) -> Vec<u8> {
    progrape::shipped_bytes(name).unwrap_or_else(|e| panic!("{e}"))
}

/// What the board must report for a container.
pub fn design_of(bs: &Bitstream) -> progrape_driver::board::Design {
    progrape::design_of(bs).expect("a container's geometry fits the board")
}

/// The evaluator the engines use in these tests (one thread per call: the mock's chips
/// already compute side by side, and small runs do not pay for more threads).
pub const ENGINE_EVAL: Evaluator = Evaluator::Fast {
    threads: 1,
    block: 0,
};

/// The evaluator of the direct emulator calls: the fast one on all cores (proved equal to
/// the reference by `pgr`'s tests; `e2e_engine` checks one case against the reference).
pub const DIRECT_EVAL: Evaluator = Evaluator::Fast {
    threads: 0,
    block: 0,
};

/// A mock board with [`PgrEngine`]s.
pub fn mock_board(cfg: MockConfig) -> MockBoard {
    MockBoard::new(cfg, |_| Box::new(PgrEngine::with_evaluator(ENGINE_EVAL))).expect("mock board")
}

/// A runtime session on a mock board whose handle is kept for faults and counters.
pub struct Rig {
    pub mock: MockBoard,
    pub session: Session,
}

impl Rig {
    /// Opens a fresh mock board and loads `bytes` into all four chips (the runtime's
    /// `Session::load_bytes`: `Board::configure` with one payload for all).
    pub fn new(bytes: Vec<u8>, cfg: MockConfig, opts: BoardOptions) -> Rig {
        let mock = mock_board(cfg);
        let mut session = Session::on_mock_board(
            mock.clone(),
            &OpenOptions {
                board: opts,
                ..OpenOptions::default()
            },
        )
        .expect("open the mock board");
        session
            .load_bytes(bytes, "test container")
            .expect("configure all four chips");
        Rig { mock, session }
    }

    /// A shipped container on a fresh board with default options.
    pub fn shipped(name: &str) -> Rig {
        Rig::new(
            shipped(name),
            MockConfig::default(),
            BoardOptions::default(),
        )
    }

    /// Loads this rig's container into all four chips again.
    pub fn configure(&mut self) -> Result<(), RunError> {
        self.session.configure()
    }

    /// Switches the board to another container (all four chips), as a simulation does
    /// between the two SPH stages.
    pub fn reload(&mut self, bytes: Vec<u8>) -> Result<(), RunError> {
        self.session.load_bytes(bytes, "test container")
    }

    /// Opens the board again after an error (the loaded container is kept, not loaded).
    pub fn reopen(&mut self) {
        self.session
            .reopen()
            .expect("the board opens again once the fault is gone");
    }

    /// Sets host parameters.
    pub fn set_params(&mut self, params: &[(&str, f64)]) {
        self.session.set_params(params).expect("host parameters");
    }

    pub fn board(&mut self) -> &mut Board {
        self.session.board()
    }

    pub fn bs(&self) -> &Bitstream {
        self.session.bitstream().expect("loaded")
    }

    pub fn codec(&self) -> &HostCodec {
        self.session.codec().expect("loaded")
    }

    pub fn geometry(&self) -> ChipGeometry {
        self.session.geometry().expect("loaded")
    }

    pub fn emulator(&self) -> &Emulator {
        self.codec().emulator()
    }
}

/// The runtime's force calculation with j chunks of at most `chunk`, per chunk.
pub fn run_on_board(
    rig: &mut Rig,
    i: &HostArrays,
    j: &HostArrays,
    chunk: usize,
) -> Result<ChunkResults, RunError> {
    rig.session.run_chunks(i, j, chunk)
}

/// The same computation by calling the emulator directly on the host data, chunk by
/// chunk of j (the board's accumulators restart with each j-memory load).
pub fn run_direct(codec: &HostCodec, i: &HostArrays, j: &HostArrays, chunk: usize) -> ChunkResults {
    progrape::run_direct(codec, i, j, chunk, DIRECT_EVAL).expect("the direct emulator run")
}

/// Asserts two host arrays equal bit for bit (`f64::to_bits`).
pub fn assert_host_bits(what: &str, a: &HostArrays, b: &HostArrays) {
    if let Some(d) = a.first_bit_difference(b) {
        panic!("{what}: {d}");
    }
}

/// Asserts a board run equals the direct one, words and host values bit for bit.
pub fn assert_same(what: &str, board: &ChunkResults, direct: &ChunkResults) {
    assert_eq!(
        board.words.len(),
        direct.words.len(),
        "{what}: chunk counts"
    );
    for (k, (b, d)) in board.words.iter().zip(&direct.words).enumerate() {
        assert_eq!(b.n, d.n, "{what}, chunk {k}: particles");
        if b != d {
            let at = b.words.iter().zip(&d.words).position(|(x, y)| x != y);
            panic!(
                "{what}, chunk {k}: accumulator words differ first at {at:?} (board {:?}, direct {:?})",
                at.map(|a| b.words[a]),
                at.map(|a| d.words[a])
            );
        }
    }
    for (k, (b, d)) in board.host.iter().zip(&direct.host).enumerate() {
        assert_host_bits(&format!("{what}, chunk {k}"), b, d);
    }
}

/// Sums the chunks as the runtime does when j does not fit one j-memory
/// (`progrape::accumulate`).
pub fn sum_chunks(codec: &HostCodec, r: &ChunkResults) -> HostArrays {
    let n = r.words.first().map_or(0, |w| w.n);
    progrape::accumulate(codec, n, r).expect("the sum over chunks")
}

/// A small deterministic generator (xorshift64*), uniform in [0, 1).
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
    }

    pub fn next_f64(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        let x = self.0.wrapping_mul(0x2545_F491_4F6C_DD1D);
        (x >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next_f64()
    }
}

/// Gravity particles: positions uniform in a cube of half-width `half`, masses in
/// [`m_lo`, `2 m_lo`).
pub fn gravity_particles(seed: u64, n: usize, half: f64, m_lo: f64) -> (Vec<f64>, Vec<f64>) {
    let mut rng = Rng::new(seed);
    let x = (0..3 * n).map(|_| rng.range(-half, half)).collect();
    let m = (0..n).map(|_| rng.range(m_lo, 2.0 * m_lo)).collect();
    (x, m)
}
