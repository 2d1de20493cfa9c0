//! VHDL generation: a checked [`Pipeline`] to synthesizable VHDL-93, and test benches that
//! compare the generated hardware with the emulator bit for bit.
//!
//! # The generated design
//!
//! [`emit_vhdl`] writes (see `docs/hdl.md` for the whole picture):
//!
//! * `pg_lib.vhd`: the primitives without tables, one entity per kind with widths,
//!   formats and latency as generics (`pg_fix_addsub`, `pg_fix_mult`, `pg_fix_accum`,
//!   `pg_log_muldiv`, `pg_log_shift`, `pg_log_expadd`) and the delay line `pg_delay`;
//! * `pg_float.vhd`: the float package and units (`pg_float_bin`, `pg_float_un`,
//!   `pg_float_cmp`, `pg_float_compz`, `pg_float_mask`, `pg_float_fixaccum`,
//!   `pg_float_accum`);
//! * `<name>_units.vhd`: one entity per configuration of a unit with a table
//!   (`pg_log_unsigned_add(_itp)`, `pg_conv_ftol`, `pg_conv_ltof`), the table a ROM
//!   constant taken from the primitive's descriptor in [`crate::prim`], the very table the
//!   emulator reads; and one per format of an SPH kernel unit (`pg_float_wtable`,
//!   `pg_float_dwtable`), the composition of float units that
//!   [`crate::prim::float::kernel`] defines;
//! * `<name>_pipe.vhd`: one physical pipeline, the IR's nodes as instances, the
//!   delay-balancing registers of [`Pipeline::timing`] (one tapped chain per producer),
//!   the valid bit delayed to every accumulator, and `NVMP` sums per accumulator;
//! * `<name>_chip.vhd`: `/NPIPE` pipelines, the i-register file, the j-memory, the
//!   control block and the result read port (the chip's side of
//!   `docs/bioler3-interface.md`).
//!
//! Every unit computes its function and then delays it by its latency (`NST` registers):
//! the pipeline is cycle-exact with the IR's timing, and synthesis retiming spreads the
//! registers into the logic.
//!
//! # Limits
//!
//! The float conversions (`pg_conv_fixtofloat`, `_floattofix`, `_floattolog`,
//! `_logtofloat`), the signed `pg_log_add`, `pg_float_unsigned_sub` and the `_itp`
//! conversions have no hardware definition here yet: [`emit_vhdl`] refuses a pipeline that
//! uses one with [`HdlError::Unsupported`], naming the node and line. Every shipped pipeline
//! (`gravity_g5`, `gravity_g5u`, `gravity_lns17`, `gravity_f32`, `sph_density`,
//! `sph_force`) is generated.

mod pipe;
mod tb;
mod units;

pub use tb::{
    PipeRun, Rng, chip_testbench, chip_vector_file, corners, pipe_testbench, pipe_vector_file,
    pipe_vectors, unit_testbench, unit_vector_file, unit_vectors,
};
pub use units::{UnitHw, eval_ref, unit_of};

use crate::emu::EmuError;
use crate::ir::{Pipeline, Role};

/// The library of primitives without tables (copied into every design).
pub const PG_LIB: &str = include_str!("pg_lib.vhd");

/// The floating-point package and units (copied into every design).
pub const PG_FLOAT: &str = include_str!("pg_float.vhd");

fn library_files() -> Vec<VhdlFile> {
    vec![
        VhdlFile {
            name: "pg_lib.vhd".into(),
            text: PG_LIB.to_string(),
        },
        VhdlFile {
            name: "pg_float.vhd".into(),
            text: PG_FLOAT.to_string(),
        },
    ]
}

/// Why no VHDL could be generated.
#[derive(Debug, thiserror::Error)]
pub enum HdlError {
    /// A node whose primitive has no hardware definition (or whose parameters it refuses).
    #[error("line {line}, `{node}`: {why}")]
    Unsupported {
        /// The node.
        node: String,
        /// Its source line.
        line: usize,
        /// What is missing.
        why: String,
    },
    /// A constant that does not fit its format.
    #[error("line {line}, constant `{node}`: {why}")]
    Const {
        /// The node.
        node: String,
        /// Its source line.
        line: usize,
        /// What is wrong.
        why: String,
    },
    /// The emulator refused the pipeline (test vectors).
    #[error("emulator: {0}")]
    Emu(Box<EmuError>),
    /// An inconsistency in the IR (a bug).
    #[error("internal HDL generator error: {why}")]
    Internal {
        /// What.
        why: String,
    },
}

/// One generated file.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct VhdlFile {
    /// File name (no directory).
    pub name: String,
    /// Its text.
    pub text: String,
}

/// A generated design.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Design {
    /// The files in analysis order.
    pub files: Vec<VhdlFile>,
    /// The pipeline entity, `<name>_pipe`.
    pub pipe: String,
    /// The chip entity, `<name>_chip`.
    pub chip: String,
    /// The pipeline's latency in clocks.
    pub latency: u32,
}

impl Design {
    /// Lines of VHDL in all files.
    pub fn lines(&self) -> usize {
        self.files.iter().map(|f| f.text.lines().count()).sum()
    }

    /// Write every file into `dir` (created if missing).
    pub fn write_to(&self, dir: &std::path::Path) -> std::io::Result<()> {
        std::fs::create_dir_all(dir)?;
        for f in &self.files {
            std::fs::write(dir.join(&f.name), &f.text)?;
        }
        Ok(())
    }
}

/// The port or signal name of an interface element: `i_xi_0` for element 0 of the vector
/// `xi`, `j_mj` for a scalar, `r_sx_2` for a result.
pub fn port_name(role: Role, var: &str, len: u32, elem: u32) -> String {
    let r = match role {
        Role::I => "i",
        Role::J => "j",
        Role::Result => "r",
    };
    // VHDL identifiers: letters, digits and single underscores, not ending in one.
    let clean: String = var
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    let mut clean = clean.trim_matches('_').to_string();
    while clean.contains("__") {
        clean = clean.replace("__", "_");
    }
    if len > 1 {
        format!("{r}_{clean}_{elem}")
    } else {
        format!("{r}_{clean}")
    }
}

/// The VHDL of `p`: library, table units, pipeline and chip (see the module docs).
pub fn emit_vhdl(p: &Pipeline) -> Result<Design, HdlError> {
    let units = pipe::node_units(p)?;
    let mut seen = std::collections::BTreeSet::new();
    let mut unit_text = String::new();
    for u in units.iter().flatten() {
        if let Some(src) = &u.source
            && seen.insert(u.entity.clone())
        {
            unit_text.push_str(src);
            unit_text.push('\n');
        }
    }
    let name = p.name().to_string();
    let mut files = library_files();
    if !unit_text.is_empty() {
        files.push(VhdlFile {
            name: format!("{name}_units.vhd"),
            text: format!(
                "-- {name}_units.vhd: the units with tables of {name}, generated by `pgr emit vhdl`.\n\n{unit_text}"
            ),
        });
    }
    files.push(VhdlFile {
        name: format!("{name}_pipe.vhd"),
        text: pipe::pipe_entity(p, &units)?,
    });
    files.push(VhdlFile {
        name: format!("{name}_chip.vhd"),
        text: pipe::chip_entity(p),
    });
    Ok(Design {
        files,
        pipe: format!("{name}_pipe"),
        chip: format!("{name}_chip"),
        latency: p.timing().latency,
    })
}

/// The VHDL of one unit for a unit bench: the library and, for a unit with a table, its
/// entity.
pub fn unit_files(u: &UnitHw) -> Vec<VhdlFile> {
    let mut files = library_files();
    if let Some(src) = &u.source {
        files.push(VhdlFile {
            name: format!("{}.vhd", u.entity),
            text: src.clone(),
        });
    }
    files
}
