//! The `.pgb` bitstream container: one pipeline, its interface and geometry, and what each
//! target (the mock device, the real board) loads.
//!
//! The byte layout, the versioning rule and the checks are specified in
//! `docs/bitstream-format.md`; this module is its reference implementation. In short, all
//! integers little-endian:
//!
//! ```text
//! preamble   magic 89 50 47 42 0D 0A 1A 0A | version u16 | flags u16 (0) | file length u64
//! header     part str | name str | design id u64 |
//!            npipe u32 | nvmp u32 | jmem depth u32 | jwords u32 | iwords u32 | fwords u32 |
//!            interface str
//! program    (version 2 only) host program: data (u32 length + bytes), the PGDL program
//! payloads   count u32, then per payload: target str | data (u32 length + bytes)
//! trailer    SHA-256 of every byte before it (32 bytes)
//! ```
//!
//! where `str` is a u32 byte length followed by that many bytes of UTF-8.
//!
//! [`Bitstream::parse`] checks, in this order: the magic, the version, the flags, the file
//! length, the checksum, the structure, the FPGA part, the geometry against the board's
//! limits ([`limits`]), the interface text and its agreement with the header, and each
//! payload (the mock's PGDL is rebuilt with `pgr`; a Xilinx `.bit` is parsed and its part
//! checked). It never panics, whatever the bytes: a property test and the `pgb` fuzz
//! target check that, and that whatever it accepts writes back byte for byte
//! ([`Bitstream::to_bytes`]).

use std::fmt;

use pgr::ir::{Interface, InterfaceError, Pipeline, Role};
use sha2::{Digest, Sha256};
use thiserror::Error;

use crate::xilinx::{BIOLER3_PART, BitFile, XilinxError};

/// The eight bytes every `.pgb` file starts with: `\x89PGB\r\n\x1a\n`. As in PNG's
/// signature, the high first byte and the CR LF / SUB / LF bytes make a file that went
/// through a text-mode transfer fail the magic check instead of the checksum.
pub const MAGIC: [u8; 8] = [0x89, b'P', b'G', b'B', 0x0D, 0x0A, 0x1A, 0x0A];

/// The newest format version, which this reader knows with [`VERSION_1`] (see the
/// versioning rule in `docs/bitstream-format.md`). Version 2 is version 1 with the host
/// program (the pipeline's PGDL, [`Bitstream::host_program`]) after the interface text, so
/// that a container for the board needs no mock payload; the writer uses it for every
/// container with a Xilinx payload and version 1 otherwise.
pub const VERSION: u16 = 2;

/// Version 1: no host program section; the host converts with the mock payload's program.
pub const VERSION_1: u16 = 1;

/// Length of the preamble: magic, version, flags, file length.
pub const PREAMBLE_LEN: usize = 8 + 2 + 2 + 8;

/// Length of the SHA-256 trailer.
pub const CHECKSUM_LEN: usize = 32;

/// The board limits a design must fit, in the widths the container uses: the values are
/// those of the interface crate (`progrape-iface`), defined once there for the driver's
/// register map, the mock device and this container.
pub mod limits {
    // All limits are small (at most 16384): the casts are exact.
    /// Pipeline slots (physical x virtual pipelines) on one chip (`MAX_SLOTS_PER_CHIP`).
    pub const MAX_SLOTS_PER_CHIP: u32 = progrape_iface::MAX_SLOTS_PER_CHIP as u32;
    /// 32-bit words per j-particle, at most (`JDIM`).
    pub const JDIM: u32 = progrape_iface::JDIM as u32;
    /// 32-bit words per i-particle, at most (`IDIM`).
    pub const IDIM: u32 = progrape_iface::IDIM as u32;
    /// 64-bit result words per i-particle, at most (`FDIM`).
    pub const FDIM: u32 = progrape_iface::FDIM as u32;
    /// j-particles per chip, at most (`JMEM_MAX_DEPTH`).
    pub const JMEM_MAX_DEPTH: u32 = progrape_iface::JMEM_MAX_DEPTH as u32;
    /// The bits a design id may use (`DESIGN_ID_MASK`): bit 31 of each 32-bit half stays
    /// clear, so that an all-ones read of either half always means a vanished board.
    pub const DESIGN_ID_MASK: u64 = progrape_iface::DESIGN_ID_MASK;
}

/// Why a container is refused (reading) or cannot be made (writing).
#[derive(Debug, Clone, PartialEq, Error)]
pub enum PgbError {
    /// The file does not start with [`MAGIC`].
    #[error(
        "not a progrape bitstream container (.pgb): it does not start with the magic \
         89 50 47 42 0D 0A 1A 0A (\"\\x89PGB\\r\\n\\x1a\\n\")"
    )]
    BadMagic,
    /// The file ends inside a field.
    #[error(
        "truncated .pgb file: it ends in the {field} at byte {offset} ({needed} bytes \
         needed, {available} left; the file is {len} bytes, its length field says \
         {declared})"
    )]
    Truncated {
        /// The field being read.
        field: &'static str,
        /// Offset of the field in the file.
        offset: usize,
        /// Bytes the field needs.
        needed: usize,
        /// Bytes left in the file.
        available: usize,
        /// Length of the file.
        len: usize,
        /// What the preamble's length field says (0 when the file ends before it).
        declared: u64,
    },
    /// The file is longer than its length field says.
    #[error(
        "the .pgb file is {len} bytes but its length field says {declared}: trailing \
         garbage, or two files glued together"
    )]
    TrailingBytes {
        /// Length of the file.
        len: usize,
        /// What the length field says.
        declared: u64,
    },
    /// The bytes between the last payload and the checksum.
    #[error(
        "{extra} unexpected bytes after the last payload at byte {offset}, before the \
         checksum: the payload count or a length field is wrong"
    )]
    ExtraBytes {
        /// Where they start.
        offset: usize,
        /// How many.
        extra: usize,
    },
    /// The format version is not one this reader knows.
    #[error(
        "the .pgb file has format version {found}, but this build reads only versions 1 \
         to {supported}: use a progrape of the version that wrote it, or rebuild the \
         container (cargo run -p progrape-bitstreams --bin build-pgb)"
    )]
    UnknownVersion {
        /// The version in the file.
        found: u16,
        /// The newest version this reader knows.
        supported: u16,
    },
    /// Flags that versions 1 and 2 do not define.
    #[error("the .pgb flags field is {found:#06x}; versions 1 and 2 define no flags (must be 0)")]
    UnknownFlags {
        /// The flags in the file.
        found: u16,
    },
    /// The SHA-256 trailer does not match the content.
    #[error(
        "checksum mismatch: the file's SHA-256 trailer is {stored} but its content hashes \
         to {computed}: the file is corrupt (a damaged copy or a partial write); copy or \
         rebuild it again"
    )]
    ChecksumMismatch {
        /// The trailer, hex.
        stored: String,
        /// The hash of the content, hex.
        computed: String,
    },
    /// A string field that is not UTF-8.
    #[error("the {field} at byte {offset} is not valid UTF-8")]
    NonUtf8 {
        /// The field.
        field: &'static str,
        /// Its offset.
        offset: usize,
    },
    /// The container is for another FPGA than the target.
    #[error(
        "the bitstream is for FPGA part {found:?}, but the target is {expected:?}: rebuild \
         it for {expected}"
    )]
    WrongPart {
        /// The part in the header.
        found: String,
        /// The part expected.
        expected: String,
    },
    /// More pipeline slots than a chip has.
    #[error(
        "the pipeline does not fit the chip: {npipe} pipelines x {nvmp} virtual pipelines \
         = {slots} slots, but a chip has {max} (MAX_SLOTS_PER_CHIP); lower /NPIPE or /NVMP"
    )]
    TooManySlots {
        /// Physical pipelines.
        npipe: u32,
        /// Virtual pipelines per physical pipeline.
        nvmp: u32,
        /// Their product.
        slots: u64,
        /// The board's limit.
        max: u32,
    },
    /// More words per particle than the board's windows hold.
    #[error(
        "the pipeline does not fit the board: {words} {unit} words per {what}, but the \
         board takes at most {max} ({limit})"
    )]
    TooManyWords {
        /// `j-particle`, `i-particle` or `result`.
        what: &'static str,
        /// `32-bit` or `64-bit`.
        unit: &'static str,
        /// Words the design needs.
        words: u32,
        /// The board's limit.
        max: u32,
        /// The limit's name (`JDIM`, `IDIM`, `FDIM`).
        limit: &'static str,
    },
    /// A j-memory deeper than the board has.
    #[error(
        "the pipeline does not fit the chip: a j-memory of {depth} j-particles, but the \
         board holds at most {max} (JMEM_MAX_DEPTH)"
    )]
    JmemTooDeep {
        /// The design's depth.
        depth: u32,
        /// The board's limit.
        max: u32,
    },
    /// A geometry field that is 0 (no pipelines, no words, no j-memory).
    #[error("the header's {field} is 0; a loadable design needs at least 1")]
    ZeroGeometry {
        /// The field.
        field: &'static str,
    },
    /// Design id 0, which the board reports for an unconfigured chip.
    #[error("the design id is 0, which the board reports for an unconfigured chip")]
    ZeroDesignId,
    /// A design id with bit 31 of a half set, which the board cannot report.
    #[error(
        "the design id {id:#018x} sets bit 31 of a 32-bit half; design ids must fit \
         {mask:#018x} so that the board can report them"
    )]
    DesignIdOutOfRange {
        /// The id.
        id: u64,
        /// The allowed bits.
        mask: u64,
    },
    /// The interface text does not parse.
    #[error("the pipeline interface text in the header is malformed")]
    BadInterface {
        /// What is wrong with it.
        #[source]
        source: InterfaceError,
    },
    /// The header and the interface disagree.
    #[error(
        "the header's {field} is {header}, but the pipeline interface gives {interface}: \
         the container is inconsistent"
    )]
    HeaderMismatch {
        /// The field.
        field: &'static str,
        /// Its value in the header.
        header: String,
        /// Its value from the interface.
        interface: String,
    },
    /// A payload for a target this build does not know.
    #[error(
        "payload {index} is for target {target:?}, which this build does not know (known: \
         \"mock\", \"xilinx\")"
    )]
    UnknownTarget {
        /// Index of the payload.
        index: usize,
        /// Its target name.
        target: String,
    },
    /// Two payloads for one target.
    #[error("two payloads for target {target:?}; a container holds at most one per target")]
    DuplicateTarget {
        /// The target.
        target: &'static str,
    },
    /// No payload at all.
    #[error("the container has no payload: nothing to load")]
    NoPayload,
    /// A mock payload with bytes after its PGDL source.
    #[error(
        "the mock payload has {extra} bytes after its PGDL source at byte {offset}: it is \
         malformed"
    )]
    MockTrailing {
        /// Where they start.
        offset: usize,
        /// How many.
        extra: usize,
    },
    /// The mock payload's PGDL does not build.
    #[error("the PGDL of pipeline {name:?} does not build")]
    MockBuild {
        /// The pipeline.
        name: String,
        /// The PGDL error.
        #[source]
        source: pgr::pgdl::Error,
    },
    /// The host program section (version 2) with bytes after its PGDL source.
    #[error(
        "the host program has {extra} bytes after its PGDL source at byte {offset}: it is \
         malformed"
    )]
    HostTrailing {
        /// Where they start.
        offset: usize,
        /// How many.
        extra: usize,
    },
    /// The host program (version 2) builds another interface than the header's.
    #[error(
        "the host program's PGDL builds a pipeline whose interface differs from the \
         header's (first difference on interface line {line}): the container is \
         inconsistent"
    )]
    HostInterfaceMismatch {
        /// First differing line (1-based).
        line: usize,
    },
    /// A version 2 container whose mock payload is another program than its host program.
    #[error(
        "the mock payload's PGDL program differs from the host program: the mock device \
         would compute another pipeline than the host converts for; rebuild the container"
    )]
    ProgramMismatch,
    /// The mock payload builds another interface than the header's.
    #[error(
        "the mock payload's PGDL builds a pipeline whose interface differs from the \
         header's (first difference on interface line {line}): the container is \
         inconsistent"
    )]
    MockInterfaceMismatch {
        /// First differing line (1-based).
        line: usize,
    },
    /// The Xilinx payload is not a valid `.bit` file.
    #[error("the xilinx payload (payload {index}) is not a valid Xilinx .bit file")]
    Xilinx {
        /// Index of the payload.
        index: usize,
        /// Why the `.bit` parser refused it.
        #[source]
        source: XilinxError,
    },
    /// The Xilinx payload was built for another part than the header says.
    #[error(
        "the xilinx payload is a .bit for part {found:?}, but the container's header says \
         {expected:?}: it was built for another FPGA"
    )]
    XilinxWrongPart {
        /// The `.bit` file's part name.
        found: String,
        /// The header's part.
        expected: String,
    },
    /// The Xilinx payload's configuration data is not whole 32-bit words.
    #[error(
        "the xilinx payload's configuration data is {len} bytes, not a whole number of \
         32-bit words: the board's configuration port takes words"
    )]
    XilinxNotWords {
        /// Length of the data field.
        len: usize,
    },
    /// A field too long for its length field (writing).
    #[error("the {field} is {len} bytes, more than its 32-bit length field can hold")]
    FieldTooLong {
        /// The field.
        field: &'static str,
        /// Its length.
        len: usize,
    },
}

/// Result type of this module.
pub type Result<T, E = PgbError> = std::result::Result<T, E>;

/// The design of one chip as the board reports it after loading (its design block: `NPIPE`,
/// `NVMP`, `JMEM_DEPTH`, `JWORDS`, `IWORDS`, `FWORDS` in `docs/bioler3-interface.md`).
/// Every chip loaded from one container reports the same values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Geometry {
    /// Physical pipelines per chip (`/NPIPE`).
    pub npipe: u32,
    /// Virtual pipelines per physical pipeline (`/NVMP`).
    pub nvmp: u32,
    /// j-memory depth in j-particles.
    pub jmem_depth: u32,
    /// 32-bit words per j-particle.
    pub jwords: u32,
    /// 32-bit words per i-particle.
    pub iwords: u32,
    /// 64-bit result words per i-particle.
    pub fwords: u32,
}

impl Geometry {
    /// The geometry of `iface` with a j-memory of `jmem_depth`: the word counts are those
    /// of the interface's packing rule (i and j in 32-bit words, results in 64-bit words).
    pub fn of_interface(iface: &Interface, jmem_depth: u32) -> Geometry {
        Geometry {
            npipe: iface.npipe,
            nvmp: iface.nvmp,
            jmem_depth,
            jwords: iface.packing(Role::J, 32).words,
            iwords: iface.packing(Role::I, 32).words,
            fwords: iface.packing(Role::Result, 64).words,
        }
    }

    /// Pipeline slots per chip: `npipe * nvmp`.
    pub fn slots(&self) -> u64 {
        u64::from(self.npipe) * u64::from(self.nvmp)
    }

    /// Refuses a geometry the board cannot hold ([`limits`]) or a zero field.
    pub fn check(&self) -> Result<()> {
        for (field, v) in [
            ("pipelines per chip (npipe)", self.npipe),
            ("virtual pipelines (nvmp)", self.nvmp),
            ("j-memory depth", self.jmem_depth),
            ("words per j-particle (jwords)", self.jwords),
            ("words per i-particle (iwords)", self.iwords),
            ("result words (fwords)", self.fwords),
        ] {
            if v == 0 {
                return Err(PgbError::ZeroGeometry { field });
            }
        }
        if self.slots() > u64::from(limits::MAX_SLOTS_PER_CHIP) {
            return Err(PgbError::TooManySlots {
                npipe: self.npipe,
                nvmp: self.nvmp,
                slots: self.slots(),
                max: limits::MAX_SLOTS_PER_CHIP,
            });
        }
        for (what, unit, words, max, limit) in [
            ("j-particle", "32-bit", self.jwords, limits::JDIM, "JDIM"),
            ("i-particle", "32-bit", self.iwords, limits::IDIM, "IDIM"),
            ("result", "64-bit", self.fwords, limits::FDIM, "FDIM"),
        ] {
            if words > max {
                return Err(PgbError::TooManyWords {
                    what,
                    unit,
                    words,
                    max,
                    limit,
                });
            }
        }
        if self.jmem_depth > limits::JMEM_MAX_DEPTH {
            return Err(PgbError::JmemTooDeep {
                depth: self.jmem_depth,
                max: limits::JMEM_MAX_DEPTH,
            });
        }
        Ok(())
    }
}

/// A target a payload is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Target {
    /// The mock device (`mock-device/`): the emulator program.
    Mock,
    /// The Bioler-3's compute FPGAs: a Xilinx `.bit` file.
    Xilinx,
}

impl Target {
    /// Every target, in the order the writer emits them.
    pub const ALL: [Target; 2] = [Target::Mock, Target::Xilinx];

    /// The name stored in the file.
    pub const fn name(self) -> &'static str {
        match self {
            Target::Mock => "mock",
            Target::Xilinx => "xilinx",
        }
    }

    /// The target called `name`, if any.
    pub fn from_name(name: &str) -> Option<Target> {
        Target::ALL.into_iter().find(|t| t.name() == name)
    }
}

impl fmt::Display for Target {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// The mock device's program: the PGDL source and the macro overrides it is built with
/// (`pgr::pgdl::parse_str_with`), so that the mock rebuilds the exact pipeline.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MockProgram {
    /// Macro overrides `(NAME, VALUE)`, in the order given to the builder.
    pub overrides: Vec<(String, String)>,
    /// The PGDL source text.
    pub source: String,
}

impl MockProgram {
    /// Builds the pipeline with `pgr`. `name` is the pipeline name; the source is parsed
    /// as the file `<name>.pgdl`, so the pipeline takes that name.
    pub fn build(&self, name: &str) -> Result<Pipeline> {
        let macros: Vec<(&str, &str)> = self
            .overrides
            .iter()
            .map(|(n, v)| (n.as_str(), v.as_str()))
            .collect();
        pgr::pgdl::parse_str_with(&format!("{name}.pgdl"), &self.source, &macros).map_err(
            |source| PgbError::MockBuild {
                name: name.to_owned(),
                source,
            },
        )
    }

    fn encode(&self, out: &mut Vec<u8>) -> Result<()> {
        put_u32(out, len_u32(self.overrides.len(), "mock override count")?);
        for (n, v) in &self.overrides {
            put_str(out, n, "mock override name")?;
            put_str(out, v, "mock override value")?;
        }
        put_str(out, &self.source, "mock PGDL source")
    }
}

/// One payload.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Payload {
    /// For the mock device.
    Mock(MockProgram),
    /// For the board: a whole Xilinx `.bit` file, checked by [`BitFile::parse`].
    Xilinx(Vec<u8>),
}

impl Payload {
    /// The payload's target.
    pub fn target(&self) -> Target {
        match self {
            Payload::Mock(_) => Target::Mock,
            Payload::Xilinx(_) => Target::Xilinx,
        }
    }
}

/// How [`Bitstream::from_pipeline`] builds a container.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BuildOptions {
    /// The FPGA part; [`BIOLER3_PART`] by default.
    pub part: String,
    /// The j-memory depth in j-particles; [`limits::JMEM_MAX_DEPTH`] by default.
    pub jmem_depth: u32,
    /// The design id. `None`: derived from the name, the interface and the mock program
    /// ([`derive_design_id`]). A container with a Xilinx payload should give the id built
    /// into that design, which is what the board reports.
    pub design_id: Option<u64>,
    /// A Xilinx `.bit` file for the board, if any. A container with one is written in
    /// version 2, with the host program section.
    pub xilinx: Option<Vec<u8>>,
    /// Whether the container has a mock payload (`true` by default). Without one it loads
    /// on a board only (through [`BuildOptions::xilinx`], which it then needs), the host
    /// converting with the host program section.
    pub mock: bool,
}

impl Default for BuildOptions {
    fn default() -> Self {
        BuildOptions {
            part: BIOLER3_PART.to_owned(),
            jmem_depth: limits::JMEM_MAX_DEPTH,
            design_id: None,
            xilinx: None,
            mock: true,
        }
    }
}

/// A checked container. Build one with [`Bitstream::from_pipeline`] or read one with
/// [`Bitstream::parse`]; either way every check of the format has passed.
#[derive(Debug, Clone, PartialEq)]
pub struct Bitstream {
    part: String,
    name: String,
    design_id: u64,
    geometry: Geometry,
    interface: Interface,
    interface_text: String,
    /// The host program section: `Some` exactly in a version 2 container.
    host: Option<MockProgram>,
    payloads: Vec<Payload>,
}

impl Bitstream {
    /// Builds the container of the pipeline `name` from its PGDL source and macro
    /// overrides: the mock payload (unless [`BuildOptions::mock`] is off), plus the Xilinx
    /// payload of `opts` if given, in which case the container is version 2 and carries
    /// the program as its host program too. Refuses what [`Bitstream::parse`] would refuse.
    pub fn from_pipeline(
        name: &str,
        pgdl_source: &str,
        overrides: &[(&str, &str)],
        opts: &BuildOptions,
    ) -> Result<Bitstream> {
        let mock = MockProgram {
            overrides: overrides
                .iter()
                .map(|(n, v)| ((*n).to_owned(), (*v).to_owned()))
                .collect(),
            source: pgdl_source.to_owned(),
        };
        let pipeline = mock.build(name)?;
        let interface = pipeline.interface;
        let interface_text = interface.to_text();
        let geometry = Geometry::of_interface(&interface, opts.jmem_depth);
        let design_id = match opts.design_id {
            Some(id) => id,
            None => derive_design_id(name, &interface_text, &mock)?,
        };
        let host = opts.xilinx.as_ref().map(|_| mock.clone());
        let mut payloads = Vec::new();
        if opts.mock {
            payloads.push(Payload::Mock(mock));
        }
        if let Some(bit) = &opts.xilinx {
            payloads.push(Payload::Xilinx(bit.clone()));
        }
        let b = Bitstream {
            part: opts.part.clone(),
            name: interface.name.clone(),
            design_id,
            geometry,
            interface,
            interface_text,
            host,
            payloads,
        };
        b.validate(&opts.part)?;
        // The writer must be able to write it, too (fields within their length fields).
        b.to_bytes()?;
        Ok(b)
    }

    /// Reads a container for the Bioler-3 ([`BIOLER3_PART`]).
    pub fn parse(bytes: &[u8]) -> Result<Bitstream> {
        Bitstream::parse_for_part(bytes, BIOLER3_PART)
    }

    /// Reads a container, refusing one for another FPGA part than `expected` (compared as
    /// [`BitFile::check_part`] does: case, `xc` prefix and speed grade aside).
    pub fn parse_for_part(bytes: &[u8], expected: &str) -> Result<Bitstream> {
        let declared = check_envelope(bytes)?;
        let body_end = bytes.len() - CHECKSUM_LEN;
        let raw = read_structure(&bytes[..body_end], bytes.len(), declared)?;
        if raw.end != body_end {
            return Err(PgbError::ExtraBytes {
                offset: raw.end,
                extra: body_end - raw.end,
            });
        }
        let b = raw.into_bitstream()?;
        b.validate(expected)?;
        tracing::debug!(
            name = %b.name,
            design_id = format_args!("{:#018x}", b.design_id),
            "read a .pgb container"
        );
        Ok(b)
    }

    /// The checks after the structure: part, geometry, interface, payloads.
    fn validate(&self, expected_part: &str) -> Result<()> {
        if !same_part(&self.part, expected_part) {
            return Err(PgbError::WrongPart {
                found: self.part.clone(),
                expected: expected_part.to_owned(),
            });
        }
        self.geometry.check()?;
        if self.design_id == 0 {
            return Err(PgbError::ZeroDesignId);
        }
        if self.design_id & !limits::DESIGN_ID_MASK != 0 {
            return Err(PgbError::DesignIdOutOfRange {
                id: self.design_id,
                mask: limits::DESIGN_ID_MASK,
            });
        }
        let from_iface = Geometry::of_interface(&self.interface, self.geometry.jmem_depth);
        let g = &self.geometry;
        for (field, header, iface) in [
            (
                "pipeline name",
                self.name.clone(),
                self.interface.name.clone(),
            ),
            ("npipe", g.npipe.to_string(), from_iface.npipe.to_string()),
            ("nvmp", g.nvmp.to_string(), from_iface.nvmp.to_string()),
            (
                "jwords",
                g.jwords.to_string(),
                from_iface.jwords.to_string(),
            ),
            (
                "iwords",
                g.iwords.to_string(),
                from_iface.iwords.to_string(),
            ),
            (
                "fwords",
                g.fwords.to_string(),
                from_iface.fwords.to_string(),
            ),
        ] {
            if header != iface {
                return Err(PgbError::HeaderMismatch {
                    field,
                    header,
                    interface: iface,
                });
            }
        }
        if let Some(h) = &self.host {
            let built = h.build(&self.name)?.interface.to_text();
            if built != self.interface_text {
                let line = first_difference(&built, &self.interface_text);
                return Err(PgbError::HostInterfaceMismatch { line });
            }
            if self.mock().is_some_and(|m| m != h) {
                return Err(PgbError::ProgramMismatch);
            }
        }
        if self.payloads.is_empty() {
            return Err(PgbError::NoPayload);
        }
        for (index, p) in self.payloads.iter().enumerate() {
            if self.payloads[..index]
                .iter()
                .any(|q| q.target() == p.target())
            {
                return Err(PgbError::DuplicateTarget {
                    target: p.target().name(),
                });
            }
            match p {
                Payload::Mock(m) => {
                    let built = m.build(&self.name)?.interface.to_text();
                    if built != self.interface_text {
                        let line = first_difference(&built, &self.interface_text);
                        return Err(PgbError::MockInterfaceMismatch { line });
                    }
                }
                Payload::Xilinx(bytes) => {
                    let bit = BitFile::parse(bytes)
                        .map_err(|source| PgbError::Xilinx { index, source })?;
                    if bit.check_part(&self.part).is_err() {
                        return Err(PgbError::XilinxWrongPart {
                            found: bit.part.to_owned(),
                            expected: self.part.clone(),
                        });
                    }
                    if bit.payload.len() % 4 != 0 {
                        return Err(PgbError::XilinxNotWords {
                            len: bit.payload.len(),
                        });
                    }
                }
            }
        }
        Ok(())
    }

    /// The container as bytes: what [`Bitstream::parse`] reads back to an equal value.
    /// Deterministic (no timestamps): the same container always gives the same bytes.
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        let mut out = Vec::with_capacity(4096);
        out.extend_from_slice(&MAGIC);
        out.extend_from_slice(&self.version().to_le_bytes());
        out.extend_from_slice(&0u16.to_le_bytes());
        out.extend_from_slice(&0u64.to_le_bytes()); // the length, patched below
        put_str(&mut out, &self.part, "FPGA part")?;
        put_str(&mut out, &self.name, "pipeline name")?;
        out.extend_from_slice(&self.design_id.to_le_bytes());
        let g = &self.geometry;
        for v in [g.npipe, g.nvmp, g.jmem_depth, g.jwords, g.iwords, g.fwords] {
            put_u32(&mut out, v);
        }
        put_str(&mut out, &self.interface_text, "interface text")?;
        if let Some(h) = &self.host {
            let mut data = Vec::new();
            h.encode(&mut data)?;
            put_bytes(&mut out, &data, "host program")?;
        }
        put_u32(&mut out, len_u32(self.payloads.len(), "payload count")?);
        for p in &self.payloads {
            put_str(&mut out, p.target().name(), "payload target")?;
            match p {
                Payload::Mock(m) => {
                    let mut data = Vec::new();
                    m.encode(&mut data)?;
                    put_bytes(&mut out, &data, "mock payload")?;
                }
                Payload::Xilinx(bytes) => put_bytes(&mut out, bytes, "xilinx payload")?,
            }
        }
        seal_body(&mut out);
        Ok(out)
    }

    /// The format version the container is (and writes back as): [`VERSION`] when it has
    /// a host program section, else [`VERSION_1`].
    pub fn version(&self) -> u16 {
        if self.host.is_some() {
            VERSION
        } else {
            VERSION_1
        }
    }

    /// The program the host converts particles with, whatever device computes: the host
    /// program section of a version 2 container, else the mock payload's program. `None`
    /// only for a version 1 container without a mock payload, which no host can drive.
    pub fn host_program(&self) -> Option<&MockProgram> {
        self.host.as_ref().or_else(|| self.mock())
    }

    /// Rebuilds the pipeline from [`Bitstream::host_program`].
    pub fn host_pipeline(&self) -> Option<Result<Pipeline>> {
        self.host_program().map(|m| m.build(&self.name))
    }

    /// The FPGA part the container is for.
    pub fn part(&self) -> &str {
        &self.part
    }

    /// The pipeline's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The design id the board reports for this design (`DESIGN_ID_LO/HI`).
    pub fn design_id(&self) -> u64 {
        self.design_id
    }

    /// The geometry every chip reports after loading.
    pub fn geometry(&self) -> Geometry {
        self.geometry
    }

    /// The pipeline's interface.
    pub fn interface(&self) -> &Interface {
        &self.interface
    }

    /// The interface's text form, as stored.
    pub fn interface_text(&self) -> &str {
        &self.interface_text
    }

    /// The payloads, in file order.
    pub fn payloads(&self) -> &[Payload] {
        &self.payloads
    }

    /// The mock device's program, if the container has one.
    pub fn mock(&self) -> Option<&MockProgram> {
        self.payloads.iter().find_map(|p| match p {
            Payload::Mock(m) => Some(m),
            Payload::Xilinx(_) => None,
        })
    }

    /// Rebuilds the pipeline from the mock payload (the mock device's path). `None` when
    /// the container has no mock payload.
    pub fn mock_pipeline(&self) -> Option<Result<Pipeline>> {
        self.mock().map(|m| m.build(&self.name))
    }

    /// The Xilinx `.bit` file's bytes, if the container has one.
    pub fn xilinx_bytes(&self) -> Option<&[u8]> {
        self.payloads.iter().find_map(|p| match p {
            Payload::Xilinx(b) => Some(b.as_slice()),
            Payload::Mock(_) => None,
        })
    }

    /// The Xilinx `.bit` file, parsed (it was checked when the container was made or
    /// read, so this is `Some(Ok(_))` whenever there is one).
    pub fn xilinx(&self) -> Option<Result<BitFile<'_>, XilinxError>> {
        self.xilinx_bytes().map(BitFile::parse)
    }
}

/// The design id derived for a container without one given: the first 8 bytes
/// (little-endian) of the SHA-256 of `progrape-design-id-v1`, then the name, the interface
/// text and the encoded mock program, each preceded by its u32 length; 1 if that is 0.
pub fn derive_design_id(name: &str, interface_text: &str, mock: &MockProgram) -> Result<u64> {
    let mut data = Vec::new();
    put_str(&mut data, "progrape-design-id-v1", "design id tag")?;
    put_str(&mut data, name, "pipeline name")?;
    put_str(&mut data, interface_text, "interface text")?;
    let mut prog = Vec::new();
    mock.encode(&mut prog)?;
    put_bytes(&mut data, &prog, "mock payload")?;
    let h = Sha256::digest(&data);
    let mut id = [0u8; 8];
    id.copy_from_slice(&h[..8]);
    Ok((u64::from_le_bytes(id) & limits::DESIGN_ID_MASK).max(1))
}

/// Rewrites the length field and the SHA-256 trailer of a container in place, so that a
/// deliberately altered file gets past the envelope checks and reaches the inner ones
/// (for tests and fuzzing). `bytes` is taken as a whole file: a preamble, a body and a
/// trailer to replace. Inputs shorter than a preamble plus a trailer are left alone.
pub fn reseal(bytes: &mut Vec<u8>) {
    if bytes.len() < PREAMBLE_LEN + CHECKSUM_LEN {
        return;
    }
    bytes.truncate(bytes.len() - CHECKSUM_LEN);
    seal_body(bytes);
}

/// Appends the trailer to `out` (preamble and body) and patches the length field.
fn seal_body(out: &mut Vec<u8>) {
    let len = (out.len() + CHECKSUM_LEN) as u64;
    out[12..20].copy_from_slice(&len.to_le_bytes());
    let h = Sha256::digest(&out[..]);
    out.extend_from_slice(&h);
}

/// Magic, version, flags, length and checksum. Returns the declared length.
fn check_envelope(bytes: &[u8]) -> Result<u64> {
    let n = bytes.len().min(MAGIC.len());
    if bytes[..n] != MAGIC[..n] {
        return Err(PgbError::BadMagic);
    }
    let truncated = |field, offset: usize, needed| PgbError::Truncated {
        field,
        offset,
        needed,
        available: bytes.len().saturating_sub(offset),
        len: bytes.len(),
        declared: 0,
    };
    if bytes.len() < 8 {
        return Err(truncated("magic", 0, 8));
    }
    if bytes.len() < 10 {
        return Err(truncated("format version", 8, 2));
    }
    let version = u16::from_le_bytes([bytes[8], bytes[9]]);
    if version != VERSION && version != VERSION_1 {
        return Err(PgbError::UnknownVersion {
            found: version,
            supported: VERSION,
        });
    }
    if bytes.len() < 12 {
        return Err(truncated("flags", 10, 2));
    }
    let flags = u16::from_le_bytes([bytes[10], bytes[11]]);
    if flags != 0 {
        return Err(PgbError::UnknownFlags { found: flags });
    }
    if bytes.len() < PREAMBLE_LEN {
        return Err(truncated("file length", 12, 8));
    }
    let mut l = [0u8; 8];
    l.copy_from_slice(&bytes[12..20]);
    let declared = u64::from_le_bytes(l);
    let len = bytes.len();
    if (len as u64) < declared {
        // Find the field the file ends in, for the message.
        let checksum_at = len.saturating_sub(CHECKSUM_LEN).max(PREAMBLE_LEN);
        let (field, offset, needed) = match read_structure(bytes, len, declared) {
            Err(PgbError::Truncated {
                field,
                offset,
                needed,
                ..
            }) => (field, offset, needed),
            // Everything up to the trailer read: the file ends in (or just before) the
            // checksum. Where exactly depends on the declared length.
            _ => {
                let at = usize::try_from(declared)
                    .map_or(checksum_at, |d| d.saturating_sub(CHECKSUM_LEN))
                    .min(len);
                ("SHA-256 checksum", at, CHECKSUM_LEN)
            }
        };
        return Err(PgbError::Truncated {
            field,
            offset,
            needed,
            available: len.saturating_sub(offset),
            len,
            declared,
        });
    }
    if (len as u64) > declared {
        return Err(PgbError::TrailingBytes { len, declared });
    }
    if len < PREAMBLE_LEN + CHECKSUM_LEN {
        // Only a hostile length field gets here: the file ends in its own checksum.
        return Err(PgbError::Truncated {
            field: "SHA-256 checksum",
            offset: PREAMBLE_LEN,
            needed: CHECKSUM_LEN,
            available: len - PREAMBLE_LEN,
            len,
            declared,
        });
    }
    let body_end = len - CHECKSUM_LEN;
    let computed = Sha256::digest(&bytes[..body_end]);
    let stored = &bytes[body_end..];
    if computed.as_slice() != stored {
        return Err(PgbError::ChecksumMismatch {
            stored: hex(stored),
            computed: hex(&computed),
        });
    }
    Ok(declared)
}

/// The fields as read, before the semantic checks.
struct Raw<'a> {
    part: &'a str,
    name: &'a str,
    design_id: u64,
    geometry: Geometry,
    interface: &'a str,
    /// The host program section's data and its offset (version 2).
    host: Option<(&'a [u8], usize)>,
    payloads: Vec<(usize, &'a str, &'a [u8], usize)>,
    end: usize,
}

impl Raw<'_> {
    fn into_bitstream(self) -> Result<Bitstream> {
        let interface = Interface::from_text(self.interface)
            .map_err(|source| PgbError::BadInterface { source })?;
        let mut payloads = Vec::new();
        for (index, target, data, offset) in self.payloads {
            let payload = match Target::from_name(target) {
                Some(Target::Mock) => Payload::Mock(read_program(data, offset, &MOCK_FIELDS)?),
                Some(Target::Xilinx) => Payload::Xilinx(data.to_vec()),
                None => {
                    return Err(PgbError::UnknownTarget {
                        index,
                        target: target.to_owned(),
                    });
                }
            };
            payloads.push(payload);
        }
        Ok(Bitstream {
            part: self.part.to_owned(),
            name: self.name.to_owned(),
            design_id: self.design_id,
            geometry: self.geometry,
            interface,
            interface_text: self.interface.to_owned(),
            host: match self.host {
                Some((data, offset)) => Some(read_program(data, offset, &HOST_FIELDS)?),
                None => None,
            },
            payloads,
        })
    }
}

/// A cursor that reports truncation with the field and offset.
struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
    /// Offset of `buf[0]` in the file.
    base: usize,
    /// For messages: the file's length and its length field.
    file_len: usize,
    declared: u64,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize, field: &'static str) -> Result<&'a [u8]> {
        let available = self.buf.len() - self.pos;
        if n > available {
            return Err(PgbError::Truncated {
                field,
                offset: self.base + self.pos,
                needed: n,
                available,
                len: self.file_len,
                declared: self.declared,
            });
        }
        let s = &self.buf[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    fn u32(&mut self, field: &'static str) -> Result<u32> {
        let b = self.take(4, field)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    fn u64(&mut self, field: &'static str) -> Result<u64> {
        let b = self.take(8, field)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        Ok(u64::from_le_bytes(a))
    }

    /// A u32 length and that many bytes. `len_field` and `field` name the two parts.
    fn bytes(&mut self, len_field: &'static str, field: &'static str) -> Result<&'a [u8]> {
        let n = self.u32(len_field)?;
        let n = usize::try_from(n).unwrap_or(usize::MAX);
        self.take(n, field)
    }

    fn str(&mut self, len_field: &'static str, field: &'static str) -> Result<&'a str> {
        let offset = self.base + self.pos + 4;
        let b = self.bytes(len_field, field)?;
        std::str::from_utf8(b).map_err(|_| PgbError::NonUtf8 { field, offset })
    }
}

/// Reads the structure of `body` (preamble and body, without the trailer). `file_len` and
/// `declared` go into truncation messages.
fn read_structure(body: &[u8], file_len: usize, declared: u64) -> Result<Raw<'_>> {
    let mut r = Reader {
        buf: body,
        pos: 0,
        base: 0,
        file_len,
        declared,
    };
    r.take(PREAMBLE_LEN, "preamble")?;
    let part = r.str("FPGA part length", "FPGA part")?;
    let name = r.str("pipeline name length", "pipeline name")?;
    let design_id = r.u64("design id")?;
    let geometry = Geometry {
        npipe: r.u32("npipe")?,
        nvmp: r.u32("nvmp")?,
        jmem_depth: r.u32("j-memory depth")?,
        jwords: r.u32("jwords")?,
        iwords: r.u32("iwords")?,
        fwords: r.u32("fwords")?,
    };
    let interface = r.str("interface text length", "interface text")?;
    let host = if body[8..10] == VERSION.to_le_bytes() {
        let offset = r.pos + 4;
        Some((r.bytes("host program length", "host program")?, offset))
    } else {
        None
    };
    let count = r.u32("payload count")?;
    let mut payloads = Vec::new();
    for index in 0..usize::try_from(count).unwrap_or(usize::MAX) {
        let target = r.str("payload target length", "payload target")?;
        let offset = r.pos + 4;
        let data = r.bytes("payload length", "payload data")?;
        payloads.push((index, target, data, offset));
    }
    Ok(Raw {
        part,
        name,
        design_id,
        geometry,
        interface,
        host,
        payloads,
        end: r.pos,
    })
}

/// The field names of an encoded program, for messages: a mock payload's or the host
/// program section's.
struct ProgramFields {
    host: bool,
    count: &'static str,
    name_len: &'static str,
    name: &'static str,
    value_len: &'static str,
    value: &'static str,
    source_len: &'static str,
    source: &'static str,
}

const MOCK_FIELDS: ProgramFields = ProgramFields {
    host: false,
    count: "mock override count",
    name_len: "mock override name length",
    name: "mock override name",
    value_len: "mock override value length",
    value: "mock override value",
    source_len: "mock PGDL source length",
    source: "mock PGDL source",
};

const HOST_FIELDS: ProgramFields = ProgramFields {
    host: true,
    count: "host override count",
    name_len: "host override name length",
    name: "host override name",
    value_len: "host override value length",
    value: "host override value",
    source_len: "host PGDL source length",
    source: "host PGDL source",
};

/// Decodes a program (a mock payload or the host program section) that starts at
/// `offset` in the file.
fn read_program(data: &[u8], offset: usize, f: &ProgramFields) -> Result<MockProgram> {
    let mut r = Reader {
        buf: data,
        pos: 0,
        base: offset,
        file_len: 0,
        declared: 0,
    };
    let count = r.u32(f.count)?;
    let mut overrides = Vec::new();
    for _ in 0..count {
        let n = r.str(f.name_len, f.name)?;
        let v = r.str(f.value_len, f.value)?;
        overrides.push((n.to_owned(), v.to_owned()));
    }
    let source = r.str(f.source_len, f.source)?;
    if r.pos != data.len() {
        let (offset, extra) = (offset + r.pos, data.len() - r.pos);
        return Err(if f.host {
            PgbError::HostTrailing { offset, extra }
        } else {
            PgbError::MockTrailing { offset, extra }
        });
    }
    Ok(MockProgram {
        overrides,
        source: source.to_owned(),
    })
}

fn len_u32(n: usize, field: &'static str) -> Result<u32> {
    u32::try_from(n).map_err(|_| PgbError::FieldTooLong { field, len: n })
}

fn put_u32(out: &mut Vec<u8>, v: u32) {
    out.extend_from_slice(&v.to_le_bytes());
}

fn put_bytes(out: &mut Vec<u8>, b: &[u8], field: &'static str) -> Result<()> {
    put_u32(out, len_u32(b.len(), field)?);
    out.extend_from_slice(b);
    Ok(())
}

fn put_str(out: &mut Vec<u8>, s: &str, field: &'static str) -> Result<()> {
    put_bytes(out, s.as_bytes(), field)
}

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

/// The 1-based number of the first line where `a` and `b` differ.
fn first_difference(a: &str, b: &str) -> usize {
    let mut la = a.lines();
    let mut lb = b.lines();
    let mut line = 1;
    loop {
        match (la.next(), lb.next()) {
            (Some(x), Some(y)) if x == y => line += 1,
            (None, None) => return line,
            _ => return line,
        }
    }
}

/// Whether two part names are the same FPGA, compared as [`BitFile::check_part`] does.
fn same_part(found: &str, expected: &str) -> bool {
    let probe = BitFile {
        design: "",
        part: found,
        date: "",
        time: "",
        payload: &[],
    };
    probe.check_part(expected).is_ok()
}
