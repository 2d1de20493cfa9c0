//! Opening a board and loading a pipeline: [`Session`], [`Target`].

use std::fmt;
use std::path::{Path, PathBuf};

use pgr::emu::pack::HostCodec;
use pgr::emu::{Emulator, Evaluator};
use progrape_bitstreams::Bitstream;
use progrape_bitstreams::shipped::bitstreams_dir;
use progrape_driver::board::{Board, BoardOptions, ChipLoad, Design};
use progrape_driver::regs::{self, ChipGeometry, NCHIP};
use progrape_driver::sysfs::{self, PciAddress, PciDeviceInfo};
use progrape_driver::vfio::{VfioOptions, VfioPci};
use progrape_mock::pgr_engine::PgrEngine;
use progrape_mock::{MockBoard, MockConfig, config_image};

use crate::error::{Error, Result};

/// The shipped pipelines, `bitstreams/<name>.pgb`.
pub const SHIPPED: [&str; 6] = [
    "gravity_g5",
    "gravity_g5u",
    "gravity_lns17",
    "gravity_f32",
    "sph_density",
    "sph_force",
];

/// Most i- or j-particles a session takes by default ([`OpenOptions::max_particles`]):
/// a guard against a count that would allocate more host memory than any run needs.
pub const DEFAULT_MAX_PARTICLES: usize = 1 << 24;

/// Which device a [`Session`] drives.
#[derive(Debug, Clone, PartialEq)]
pub enum Target {
    /// A real board if the sysfs scan finds one that opens, else the mock device (unless
    /// [`OpenOptions::allow_mock`] is off).
    Auto,
    /// The mock device, with these settings.
    Mock(MockOptions),
    /// The real board at this PCI address, through vfio-pci.
    Vfio(PciAddress),
}

/// How the mock device is built.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MockOptions {
    /// The board's settings (interrupts, timing model, ...).
    pub config: MockConfig,
    /// Threads of the mock board's emulator (0: all cores). The chips of a run, configured
    /// with one design, compute in one emulator call on these threads, the thread that
    /// starts the run among them (`progrape_mock::Engine::batches`).
    pub threads: usize,
    /// Configure the mock chips as a board is configured: from the container's `xilinx`
    /// payload (the data field of its `.bit` file, which for a mock chip holds the mock's
    /// frame: `progrape_mock::xilinx_route`), the host converting with the container's host
    /// program ([`Bitstream::host_program`]), so that a container for the board without a
    /// mock payload runs on the mock. Off by default: the mock takes its frame around the
    /// whole container and needs its mock payload.
    pub xilinx_route: bool,
}

/// How a [`Session`] opens its device.
#[derive(Debug, Clone, PartialEq)]
pub struct OpenOptions {
    /// How the driver drives the board (interrupts, retries, timeouts).
    pub board: BoardOptions,
    /// The mock device that [`Target::Auto`] falls back to.
    pub mock: MockOptions,
    /// Whether [`Target::Auto`] may fall back to the mock device.
    pub allow_mock: bool,
    /// The sysfs root of the board scan (`/sys`).
    pub sysfs_root: PathBuf,
    /// Most i- and j-particles one run takes.
    pub max_particles: usize,
    /// Write each batch's i-particles while the previous batch runs (on by default): the
    /// board copies the i-registers and counts into the pipelines at `RUN`
    /// (docs/bioler3-interface.md 3.1), so the PIO of batch k+1 overlaps the run of batch
    /// k. Off: every batch is written, run and read in turn. The results are the same.
    pub overlap_pio: bool,
}

impl Default for OpenOptions {
    fn default() -> Self {
        OpenOptions {
            board: BoardOptions::default(),
            mock: MockOptions::default(),
            allow_mock: true,
            sysfs_root: PathBuf::from(sysfs::SYSFS_ROOT),
            max_particles: DEFAULT_MAX_PARTICLES,
            overlap_pio: true,
        }
    }
}

/// The device behind a session.
#[derive(Clone)]
enum Backend {
    Mock(MockBoard),
    Vfio(PciAddress),
}

/// What a session drives, for messages.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Device {
    /// The mock device; `reason` says why it was chosen.
    Mock {
        /// Why (asked for, or what the scan found).
        reason: String,
    },
    /// A real board.
    Board {
        /// Its PCI address.
        address: PciAddress,
    },
}

impl fmt::Display for Device {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Device::Mock { reason } => write!(f, "mock Bioler-3 (software; {reason})"),
            Device::Board { address } => write!(f, "Bioler-3 at {address}"),
        }
    }
}

/// A loaded container: what the host needs to drive it.
pub(crate) struct Loaded {
    pub(crate) bs: Bitstream,
    pub(crate) codec: HostCodec,
    pub(crate) design: Design,
    /// What goes to the configuration ports.
    image: Vec<u8>,
}

/// A board (real or mock) with at most one pipeline loaded into all four chips.
///
/// ```
/// use pgr::emu::HostArrays;
/// use progrape::{MockOptions, OpenOptions, Session, Target};
///
/// let mut s = Session::open_with(Target::Mock(MockOptions::default()), &OpenOptions::default())
///     .expect("the mock device opens");
/// s.load_shipped("gravity_g5").expect("a shipped pipeline");
/// s.set_params(&[("mmin", 1e-5)]).expect("a parameter of gravity_g5");
/// let x = vec![0.1, 0.0, 0.0, -0.1, 0.0, 0.0];
/// let j = HostArrays::new(2).with("x", x.clone()).with("m", vec![0.01, 0.01]);
/// let i = HostArrays::new(2).with("x", x).with("eps2", vec![1e-4]);
/// let f = s.run(&i, &j).expect("the run");
/// // The two particles attract each other.
/// assert!(f.values["a"][0] < 0.0 && f.values["a"][3] > 0.0);
/// ```
pub struct Session {
    pub(crate) board: Board,
    backend: Backend,
    device: Device,
    opts: OpenOptions,
    pub(crate) loaded: Option<Loaded>,
    /// The j-particles of the following runs and what the j-memory holds of them.
    pub(crate) resident: Option<crate::run::Resident>,
    /// The words' buffer of a dropped j-set, for the next j-load (`Session::prepare_j`).
    pub(crate) j_spare: std::sync::Arc<crate::run::Spare>,
    /// The i-particles' words of the last run, whose buffer the next run reuses.
    pub(crate) i_spare: Vec<u32>,
}

impl fmt::Debug for Session {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Session")
            .field("device", &self.device)
            .field("pipeline", &self.loaded.as_ref().map(|l| l.bs.name()))
            .finish_non_exhaustive()
    }
}

/// The boards the sysfs scan finds under `root` (vendor and device id of
/// `progrape_driver::regs`), with what sysfs says about each.
pub fn find_boards(root: &Path) -> Result<Vec<PciDeviceInfo>> {
    let found = sysfs::find_by_id(root, regs::PCI_VENDOR_ID, regs::PCI_DEVICE_ID)?;
    found
        .into_iter()
        .map(|a| PciDeviceInfo::read(root, a).map_err(Error::from))
        .collect()
}

/// What the board must report for a container: its design id and geometry.
pub fn design_of(bs: &Bitstream) -> Result<Design> {
    let g = bs.geometry();
    let geometry = ChipGeometry::new(
        g.npipe as usize,
        g.nvmp as usize,
        g.jmem_depth as usize,
        g.jwords as usize,
        g.iwords as usize,
        g.fwords as usize,
    )
    .map_err(|e| Error::BadContainer {
        what: bs.name().to_string(),
        reason: format!("its geometry does not fit the board: {e}"),
    })?;
    Ok(Design {
        id: bs.design_id(),
        geometry,
    })
}

/// The bytes of the shipped container `name` (one of [`SHIPPED`]).
pub fn shipped_bytes(name: &str) -> Result<Vec<u8>> {
    if !SHIPPED.contains(&name) {
        return Err(Error::UnknownPipeline {
            name: name.to_string(),
            known: SHIPPED.join(", "),
        });
    }
    let path = bitstreams_dir().join(format!("{name}.pgb"));
    std::fs::read(&path).map_err(|source| Error::Read { path, source })
}

/// A mock board whose chips compute with [`PgrEngine`] on `threads` threads each.
fn mock_board(m: &MockOptions) -> Result<MockBoard> {
    let eval = Evaluator::Fast {
        threads: m.threads,
        block: 0,
    };
    Ok(MockBoard::new(m.config.clone(), |_| {
        Box::new(PgrEngine::with_evaluator(eval))
    })?)
}

impl Session {
    /// Opens `target` with default options.
    pub fn open(target: Target) -> Result<Session> {
        Session::open_with(target, &OpenOptions::default())
    }

    /// Opens `target`. [`Target::Auto`] scans sysfs for boards and opens the first that
    /// opens; when none does it says so in the log (`info`) and opens the mock device, or
    /// fails with [`Error::NoBoard`] if [`OpenOptions::allow_mock`] is off.
    pub fn open_with(target: Target, opts: &OpenOptions) -> Result<Session> {
        match target {
            Target::Mock(m) => {
                let mock = mock_board(&m)?;
                let mut opts = opts.clone();
                opts.mock = m;
                Session::on_mock(mock, "asked for".to_string(), opts)
            }
            Target::Vfio(address) => Session::on_vfio(address, opts.clone()),
            Target::Auto => {
                let detail = match find_boards(&opts.sysfs_root) {
                    Err(e) => format!("the sysfs scan failed: {e}"),
                    Ok(found) if found.is_empty() => "no board found".to_string(),
                    Ok(found) => {
                        let mut why = Vec::new();
                        for info in found {
                            match Session::on_vfio(info.address, opts.clone()) {
                                Ok(s) => return Ok(s),
                                Err(e) => {
                                    tracing::warn!(bdf = %info.address, error = %e, "board found but not openable");
                                    why.push(format!("{} does not open: {e}", info.address));
                                }
                            }
                        }
                        why.join("; ")
                    }
                };
                if !opts.allow_mock {
                    return Err(Error::NoBoard { detail });
                }
                tracing::info!("{detail}: using the mock device");
                let mock = mock_board(&opts.mock)?;
                Session::on_mock(mock, detail, opts.clone())
            }
        }
    }

    /// A session on an existing mock board (for tests that keep its handle to inject
    /// faults or read its counters).
    pub fn on_mock_board(mock: MockBoard, opts: &OpenOptions) -> Result<Session> {
        Session::on_mock(mock, "given".to_string(), opts.clone())
    }

    fn on_mock(mock: MockBoard, reason: String, opts: OpenOptions) -> Result<Session> {
        let board = Board::open(Box::new(mock.clone()), opts.board)?;
        Ok(Session {
            board,
            backend: Backend::Mock(mock),
            device: Device::Mock { reason },
            opts,
            loaded: None,
            resident: None,
            j_spare: Default::default(),
            i_spare: Vec::new(),
        })
    }

    fn on_vfio(address: PciAddress, opts: OpenOptions) -> Result<Session> {
        let vopts = VfioOptions {
            sysfs_root: opts.sysfs_root.clone(),
            ..VfioOptions::default()
        };
        let dev = VfioPci::open(address, &vopts)?;
        let board = Board::open(Box::new(dev), opts.board)?;
        Ok(Session {
            board,
            backend: Backend::Vfio(address),
            device: Device::Board { address },
            opts,
            loaded: None,
            resident: None,
            j_spare: Default::default(),
            i_spare: Vec::new(),
        })
    }

    /// Opens the same device again (after an error that asks for it), keeping the loaded
    /// container's record; call [`Session::configure`] to load it again.
    pub fn reopen(&mut self) -> Result<()> {
        // The board releases its device (and DMA buffer) before the new one is opened: a
        // VFIO group opens once per process.
        match &self.backend {
            Backend::Mock(m) => {
                let m = m.clone();
                self.board
                    .reopen_with(move || Ok::<_, progrape_driver::Error>(Box::new(m)))?;
            }
            Backend::Vfio(a) => {
                let (a, vopts) = (
                    *a,
                    VfioOptions {
                        sysfs_root: self.opts.sysfs_root.clone(),
                        ..VfioOptions::default()
                    },
                );
                self.board
                    .reopen_with(move || VfioPci::open(a, &vopts).map(|d| Box::new(d) as _))?;
            }
        }
        Ok(())
    }

    /// What this session drives.
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// The mock board's handle, when the device is the mock.
    pub fn mock(&self) -> Option<&MockBoard> {
        match &self.backend {
            Backend::Mock(m) => Some(m),
            Backend::Vfio(_) => None,
        }
    }

    /// The driver's board, for what the session does not cover.
    pub fn board(&mut self) -> &mut Board {
        &mut self.board
    }

    /// What each chip has loaded, as the driver recorded it.
    pub fn designs(&self) -> &[Option<Design>; NCHIP] {
        self.board.designs()
    }

    /// The options the session was opened with.
    pub fn options(&self) -> &OpenOptions {
        &self.opts
    }

    /// Loads the shipped pipeline `name` (one of [`SHIPPED`]) into all four chips.
    pub fn load_shipped(&mut self, name: &str) -> Result<()> {
        let bytes = shipped_bytes(name)?;
        self.load_bytes(bytes, name)
    }

    /// Loads the container file `path` into all four chips.
    pub fn load_file(&mut self, path: &Path) -> Result<()> {
        let bytes = std::fs::read(path).map_err(|source| Error::Read {
            path: path.to_path_buf(),
            source,
        })?;
        self.load_bytes(bytes, &path.display().to_string())
    }

    /// Loads `name` if it is a shipped pipeline, else the file at that path.
    pub fn load(&mut self, name: &str) -> Result<()> {
        if SHIPPED.contains(&name) {
            return self.load_shipped(name);
        }
        let path = Path::new(name);
        if path.extension().is_some_and(|e| e == "pgb") && path.exists() {
            return self.load_file(path);
        }
        Err(Error::UnknownPipeline {
            name: name.to_string(),
            known: SHIPPED.join(", "),
        })
    }

    /// Loads a container's bytes (`what` names it in messages) into all four chips. On
    /// error the session keeps no pipeline.
    pub fn load_bytes(&mut self, bytes: Vec<u8>, what: &str) -> Result<()> {
        self.loaded = None;
        self.resident = None;
        let bad = |reason: String| Error::BadContainer {
            what: what.to_string(),
            reason,
        };
        let bs = Bitstream::parse(&bytes).map_err(|e| bad(e.to_string()))?;
        let no_payload = |payload| Error::NoPayload {
            name: bs.name().to_string(),
            payload,
            device: self.device.to_string(),
        };
        // What the chips are configured with: the board takes the `.bit` file's
        // configuration data (field `e`), whatever else the container holds, and so does
        // the mock on the board's route; the mock otherwise takes its frame around the
        // whole container, which its chips read the mock payload from.
        let board_route = match self.backend {
            Backend::Vfio(_) => true,
            Backend::Mock(_) => self.opts.mock.xilinx_route,
        };
        let image = if board_route {
            bs.xilinx()
                .ok_or_else(|| no_payload("Xilinx"))?
                .map_err(|e| bad(format!("its Xilinx payload: {e}")))?
                .payload
                .to_vec()
        } else {
            if bs.mock().is_none() {
                return Err(no_payload("mock"));
            }
            config_image(&bytes)?
        };
        // The host side is the emulator's conversion, whichever device computes, built
        // from the container's host program: its own section (format version 2), else the
        // mock payload's program (docs/bitstream-format.md, 2a).
        let pipeline = bs
            .host_pipeline()
            .ok_or_else(|| {
                bad(
                    "it carries no host program: a version 1 container without a mock \
                     payload has no PGDL for the host to convert particles with; rebuild it \
                     (build-pgb or progrape-ctl pack write version 2, which carries one)"
                        .to_string(),
                )
            })?
            .map_err(|e| bad(format!("its pipeline does not build: {e}")))?;
        let codec = HostCodec::new(&pipeline)?;
        let design = design_of(&bs)?;
        self.loaded = Some(Loaded {
            bs,
            codec,
            design,
            image,
        });
        self.configure()
    }

    /// Loads the current container into all four chips again (after a reset or
    /// [`Session::reopen`]).
    pub fn configure(&mut self) -> Result<()> {
        // A configuration clears the chips' memories: the j-set is loaded again at the next
        // run.
        if let Some(r) = self.resident.as_mut() {
            r.chunk = None;
        }
        let l = self.loaded.as_ref().ok_or(Error::NotLoaded)?;
        let loads: Vec<ChipLoad<'_>> = (0..NCHIP)
            .map(|chip| ChipLoad {
                chip,
                payload: &l.image,
                expected: l.design,
            })
            .collect();
        self.board.configure(&loads)?;
        tracing::debug!(pipeline = l.bs.name(), "configured all four chips");
        Ok(())
    }

    fn loaded(&self) -> Result<&Loaded> {
        self.loaded.as_ref().ok_or(Error::NotLoaded)
    }

    /// Sets host parameters (GRAPE's `set_range`: `xsize`, `mmin`, `xmin`, ...): the
    /// pipeline's defaults with `params` applied. An unknown name is refused and nothing
    /// changes.
    pub fn set_params(&mut self, params: &[(&str, f64)]) -> Result<()> {
        let l = self.loaded.as_mut().ok_or(Error::NotLoaded)?;
        let p: Vec<(String, f64)> = params.iter().map(|(k, v)| (k.to_string(), *v)).collect();
        l.codec.set_params(&p)?;
        // The j-set was converted at the old parameters.
        self.resident = None;
        Ok(())
    }

    /// The loaded container.
    pub fn bitstream(&self) -> Result<&Bitstream> {
        Ok(&self.loaded()?.bs)
    }

    /// The loaded pipeline's host codec (conversions, packing, parameters).
    pub fn codec(&self) -> Result<&HostCodec> {
        Ok(&self.loaded()?.codec)
    }

    /// The loaded pipeline's emulator.
    pub fn emulator(&self) -> Result<&Emulator> {
        Ok(self.loaded()?.codec.emulator())
    }

    /// The loaded design's geometry (slots per chip, j-memory depth, words).
    pub fn geometry(&self) -> Result<ChipGeometry> {
        Ok(self.loaded()?.design.geometry)
    }

    /// The loaded design (id and geometry).
    pub fn design(&self) -> Result<Design> {
        Ok(self.loaded()?.design)
    }
}
