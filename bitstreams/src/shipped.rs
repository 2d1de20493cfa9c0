//! The shipped pipelines: every `bitstreams/pgdl/<name>.pgdl`, built into
//! `bitstreams/<name>.pgb` by one command,
//!
//! ```text
//! cargo run -p progrape-bitstreams --bin build-pgb
//! ```
//!
//! The output is deterministic (no timestamps, files in name order), so a test rebuilds
//! the containers in memory and checks that the committed files are byte-identical.

use std::path::{Path, PathBuf};

use thiserror::Error;

use crate::pgb::{Bitstream, BuildOptions, PgbError};

/// The command that rebuilds the committed containers.
pub const BUILD_COMMAND: &str = "cargo run -p progrape-bitstreams --bin build-pgb";

/// Macro overrides the shipped pipelines are built with, by pipeline name. The SPH
/// pipelines are built at the seed paper's mantissa of 16 bits, stated here so that the
/// container records it even if a file's default changes. Pipelines not listed are built
/// as written.
pub const OVERRIDES: &[(&str, &[(&str, &str)])] = &[
    ("sph_density", &[("NMAN", "16")]),
    ("sph_force", &[("NMAN", "16")]),
];

/// Why the shipped containers cannot be built.
#[derive(Debug, Error)]
pub enum ShippedError {
    /// A file or folder cannot be read or written.
    #[error("{path}: {action} failed")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// `read`, `write` or `list`.
        action: &'static str,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// A file name that is not UTF-8.
    #[error("{path}: the file name is not UTF-8")]
    BadName {
        /// The file.
        path: PathBuf,
    },
    /// `--npipe` / `--nvmp` for a source without the directive.
    #[error("{path}: no `{directive}` directive to set; add one to the PGDL source")]
    NoDirective {
        /// The PGDL file.
        path: PathBuf,
        /// The directive.
        directive: &'static str,
    },
    /// A j-memory depth that is not `2^JMEM_AW`.
    #[error("j-memory depth {depth}: the chip's j-memory has 2^JMEM_AW rows; give a power of two")]
    JmemDepth {
        /// The depth given.
        depth: u32,
    },
    /// A pipeline whose container cannot be built.
    #[error("{path}: cannot build its container")]
    Build {
        /// The PGDL file.
        path: PathBuf,
        /// Why.
        #[source]
        source: Box<PgbError>,
    },
}

/// What `build-pgb --bit` builds: the container of one pipeline carrying a vendor `.bit`
/// as its `xilinx` payload besides the mock payload, its header describing the synthesised
/// chip.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BitOptions {
    /// The `.bit` file's bytes (checked: a parsable header, the part, whole words).
    pub bit: Vec<u8>,
    /// Physical pipelines of the synthesised chip (its `NPIPE` generic); `None`: the
    /// PGDL's `/NPIPE`.
    pub npipe: Option<u32>,
    /// Virtual pipelines (`NVMP`); `None`: the PGDL's `/NVMP`.
    pub nvmp: Option<u32>,
    /// j-memory depth, `2^JMEM_AW` (a power of two); `None`: 4096, the chip entity's
    /// default `JMEM_AW = 12`.
    pub jmem_depth: Option<u32>,
    /// The FPGA part; `None`: the Bioler-3's.
    pub part: Option<String>,
    /// The design id built into the design; `None`: derived as for the mock containers.
    pub design_id: Option<u64>,
}

/// The default j-memory depth of a `.bit` container: the chip entity's `JMEM_AW = 12`.
pub const BIT_JMEM_DEPTH: u32 = 4096;

/// `src` with its directive `/NAME ...;` replaced by `/NAME value;` (the first line that
/// starts with it), or `None` when it has none.
fn set_directive(src: &str, name: &str, value: u32) -> Option<String> {
    let mut found = false;
    let lines: Vec<String> = src
        .lines()
        .map(|l| {
            let t = l.trim_start();
            let is_it = t
                .strip_prefix(name)
                .is_some_and(|rest| rest.starts_with([' ', '\t', ';']));
            if is_it && !found {
                found = true;
                format!("{name} {value};")
            } else {
                l.to_owned()
            }
        })
        .collect();
    found.then(|| lines.join("\n") + "\n")
}

/// The container of the pipeline `pgdl` (a `.pgdl` file; its stem is the name, its
/// overrides those of [`OVERRIDES`]) with the `.bit` of `o` as its `xilinx` payload. With
/// `npipe` / `nvmp` the source's directives are rewritten, so that the mock payload, the
/// interface and the header all describe the synthesised chip.
pub fn build_with_bit(pgdl: &Path, o: &BitOptions) -> Result<Bitstream, ShippedError> {
    let name = pgdl
        .file_stem()
        .and_then(|s| s.to_str())
        .ok_or_else(|| ShippedError::BadName {
            path: pgdl.to_path_buf(),
        })?
        .to_owned();
    let mut source = std::fs::read_to_string(pgdl).map_err(|source| ShippedError::Io {
        path: pgdl.to_path_buf(),
        action: "read",
        source,
    })?;
    for (directive, v) in [("/NPIPE", o.npipe), ("/NVMP", o.nvmp)] {
        if let Some(v) = v {
            source =
                set_directive(&source, directive, v).ok_or_else(|| ShippedError::NoDirective {
                    path: pgdl.to_path_buf(),
                    directive,
                })?;
        }
    }
    let jmem_depth = o.jmem_depth.unwrap_or(BIT_JMEM_DEPTH);
    if !jmem_depth.is_power_of_two() {
        return Err(ShippedError::JmemDepth { depth: jmem_depth });
    }
    let mut opts = BuildOptions {
        jmem_depth,
        design_id: o.design_id,
        xilinx: Some(o.bit.clone()),
        ..BuildOptions::default()
    };
    if let Some(part) = &o.part {
        opts.part = part.clone();
    }
    Bitstream::from_pipeline(&name, &source, overrides_of(&name), &opts).map_err(|source| {
        ShippedError::Build {
            path: pgdl.to_path_buf(),
            source: Box::new(source),
        }
    })
}

/// One shipped container.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Shipped {
    /// The pipeline name (the PGDL file's stem).
    pub name: String,
    /// The container's bytes.
    pub bytes: Vec<u8>,
}

/// The crate's folder, `bitstreams/`, where the containers are written.
pub fn bitstreams_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The folder of the shipped PGDL sources, `bitstreams/pgdl/`.
pub fn pgdl_dir() -> PathBuf {
    bitstreams_dir().join("pgdl")
}

/// The overrides of pipeline `name` ([`OVERRIDES`]).
pub fn overrides_of(name: &str) -> &'static [(&'static str, &'static str)] {
    OVERRIDES
        .iter()
        .find(|(n, _)| *n == name)
        .map_or(&[], |(_, o)| o)
}

/// Builds the container of every `<name>.pgdl` in `dir`, in name order, with the default
/// [`BuildOptions`] and the overrides of [`OVERRIDES`].
pub fn build_all(dir: &Path) -> Result<Vec<Shipped>, ShippedError> {
    let io = |path: &Path, action| {
        let path = path.to_path_buf();
        move |source| ShippedError::Io {
            path,
            action,
            source,
        }
    };
    let mut files = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(io(dir, "list"))? {
        let path = entry.map_err(io(dir, "list"))?.path();
        if path.extension().is_some_and(|e| e == "pgdl") {
            files.push(path);
        }
    }
    files.sort();
    let mut out = Vec::new();
    for path in files {
        let name = path
            .file_stem()
            .and_then(|s| s.to_str())
            .ok_or_else(|| ShippedError::BadName { path: path.clone() })?
            .to_owned();
        let source = std::fs::read_to_string(&path).map_err(io(&path, "read"))?;
        let b = Bitstream::from_pipeline(
            &name,
            &source,
            overrides_of(&name),
            &BuildOptions::default(),
        )
        .map_err(|source| ShippedError::Build {
            path: path.clone(),
            source: Box::new(source),
        })?;
        let bytes = b.to_bytes().map_err(|source| ShippedError::Build {
            path: path.clone(),
            source: Box::new(source),
        })?;
        out.push(Shipped { name, bytes });
    }
    Ok(out)
}
