//! `pgr`: check a PGDL pipeline, describe it, or run it in the bit-exact emulator on
//! particles read from CSV.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use pgr::emu::{EmuError, Emulator, Evaluator, HostArrays};
use pgr::ir::{Pipeline, Role};

const CSV_HELP: &str = "\
CSV CONVENTIONS
  Input files: the first line is a header of column names, then one line per particle.
  Fields are separated by commas; spaces around a field are ignored; no quoting; blank
  lines and lines starting with '#' are skipped. A column is named by the host name of an
  interface variable as the pipeline declares it (`pgr info FILE` lists them): a scalar
  by its name (`m`, `h`), the elements of a vector by the name and the index in brackets
  (`x[0],x[1],x[2]`). Columns the pipeline does not read are ignored, so one file can
  serve several pipelines. A value that is one for all particles (a host name without
  `[]` such as gravity's `eps2`) may be given as a column or as `--param eps2=VALUE`.
  Values are host units; the pipeline's scales are applied with the host parameters
  (`/PARAM`, set with `--param NAME=VALUE`).

  Output: a header of the results' host names in the same convention (`a[0],a[1],a[2],p`)
  and one line per i-particle, in input order, every number in Rust's shortest
  round-trip form (reading it back gives the same f64).

EXIT STATUS
  0 on success, 1 on any error (diagnostics, bad CSV, values the device formats cannot
  hold), 2 on a usage error.";

#[derive(Parser)]
#[command(
    name = "pgr",
    version,
    about = "PGDL pipelines: check, describe, emulate bit-exactly",
    after_long_help = CSV_HELP
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum EmitCmd {
    /// Synthesizable VHDL-93: `pg_lib.vhd`, `<name>_units.vhd`, `<name>_pipe.vhd`,
    /// `<name>_chip.vhd` (docs/hdl.md).
    Vhdl {
        /// The PGDL file.
        file: PathBuf,
        /// The output directory (created if missing).
        #[arg(short = 'o', long = "output", value_name = "DIR")]
        output: PathBuf,
        /// Replace a `#define` of the file; may be repeated.
        #[arg(long = "define", short = 'D', value_name = "MACRO=VALUE")]
        defines: Vec<String>,
    },
    /// Test benches with vectors from the emulator: `tb_<name>_pipe.vhd` (every result
    /// compared on every clock) and `tb_<name>_chip.vhd` (a run through the chip's ports),
    /// with the design itself. Run them with `ghdl -a --std=93 *.vhd; ghdl -r --std=93
    /// tb_<name>_pipe` in DIR; each prints `PGR-TB checks=N errors=E`.
    Testbench {
        /// The PGDL file.
        file: PathBuf,
        /// The output directory (created if missing).
        #[arg(short = 'o', long = "output", value_name = "DIR")]
        output: PathBuf,
        /// Replace a `#define` of the file; may be repeated.
        #[arg(long = "define", short = 'D', value_name = "MACRO=VALUE")]
        defines: Vec<String>,
        /// Runs (i-particles) of the pipeline bench.
        #[arg(long, default_value_t = 4)]
        runs: usize,
        /// j-particles per run.
        #[arg(long, default_value_t = 32)]
        nj: usize,
        /// Seed of the random vectors.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// `NPIPE` of the chip bench (the design's own is often too big to simulate
        /// quickly).
        #[arg(long, default_value_t = 2)]
        npipe: u32,
        /// `NVMP` of the chip bench.
        #[arg(long, default_value_t = 2)]
        nvmp: u32,
    },
}

#[derive(Subcommand)]
enum Cmd {
    /// Parse and check a PGDL file; print diagnostics with the source line and a caret.
    Check {
        /// The PGDL file.
        file: PathBuf,
        /// Replace a `#define` of the file (`NMAN=23`); may be repeated.
        #[arg(long = "define", short = 'D', value_name = "MACRO=VALUE")]
        defines: Vec<String>,
    },
    /// Print a pipeline's interface (variables, formats, scales, packing), latency,
    /// delay-balancing registers and operation count.
    Info {
        /// The PGDL file.
        file: PathBuf,
        /// Replace a `#define` of the file; may be repeated.
        #[arg(long = "define", short = 'D', value_name = "MACRO=VALUE")]
        defines: Vec<String>,
        /// Also print the interface in its text form (what the bitstream container stores).
        #[arg(long)]
        interface: bool,
    },
    /// Generate hardware: `pgr emit vhdl FILE -o DIR` writes the design, `pgr emit
    /// testbench FILE -o DIR` the benches and their vectors from the emulator.
    Emit {
        #[command(subcommand)]
        what: EmitCmd,
    },
    /// Run a pipeline in the bit-exact emulator: every i-particle against every
    /// j-particle (one run of the board, j in file order), results to CSV.
    #[command(after_long_help = CSV_HELP)]
    Emulate {
        /// The PGDL file.
        file: PathBuf,
        /// The i-particles (CSV, see below).
        #[arg(long = "i", value_name = "I.csv")]
        i: PathBuf,
        /// The j-particles (CSV, see below).
        #[arg(long = "j", value_name = "J.csv")]
        j: PathBuf,
        /// A host parameter (`/PARAM`, e.g. `xsize=4`) or a value for all particles
        /// (e.g. `eps2=1e-4`); may be repeated.
        #[arg(long = "param", short = 'p', value_name = "NAME=VALUE")]
        params: Vec<String>,
        /// Replace a `#define` of the file (`NMAN=23`); may be repeated.
        #[arg(long = "define", short = 'D', value_name = "MACRO=VALUE")]
        defines: Vec<String>,
        /// Threads of the fast evaluator (0: all cores).
        #[arg(long, default_value_t = 0)]
        threads: usize,
        /// Use the plain reference interpreter (slow; equal bit for bit).
        #[arg(long)]
        reference: bool,
        /// The output CSV.
        #[arg(short = 'o', long = "output", value_name = "OUT.csv")]
        output: PathBuf,
    },
}

/// A failure with its message (already complete).
struct Fail(String);

impl From<String> for Fail {
    fn from(s: String) -> Fail {
        Fail(s)
    }
}

fn split_assign(s: &str, what: &str) -> Result<(String, String), Fail> {
    match s.split_once('=') {
        Some((n, v)) if !n.trim().is_empty() => Ok((n.trim().to_string(), v.trim().to_string())),
        _ => Err(Fail(format!("{what} `{s}`: expected NAME=VALUE"))),
    }
}

fn load(file: &Path, defines: &[String]) -> Result<Pipeline, Fail> {
    let defs: Vec<(String, String)> = defines
        .iter()
        .map(|d| split_assign(d, "--define"))
        .collect::<Result<_, _>>()?;
    let refs: Vec<(&str, &str)> = defs.iter().map(|(a, b)| (a.as_str(), b.as_str())).collect();
    pgr::pgdl::parse_file_with(file, &refs).map_err(|e| Fail(e.render()))
}

/// A parsed CSV file: header and rows of numbers.
struct Csv {
    path: String,
    header: Vec<String>,
    /// (line number, values)
    rows: Vec<(usize, Vec<f64>)>,
}

fn read_csv(path: &Path) -> Result<Csv, Fail> {
    let shown = path.display().to_string();
    let text =
        std::fs::read_to_string(path).map_err(|e| Fail(format!("{shown}: cannot read: {e}")))?;
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(k, l)| (k + 1, l.trim()))
        .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'));
    let Some((_, head)) = lines.next() else {
        return Err(Fail(format!(
            "{shown}: empty file; expected a header line of column names"
        )));
    };
    let header: Vec<String> = head.split(',').map(|h| h.trim().to_string()).collect();
    for (k, h) in header.iter().enumerate() {
        if h.is_empty() {
            return Err(Fail(format!(
                "{shown}, line 1, column {}: empty column name",
                k + 1
            )));
        }
        if header[..k].contains(h) {
            return Err(Fail(format!("{shown}, line 1: column `{h}` appears twice")));
        }
    }
    let mut rows = Vec::new();
    for (line, l) in lines {
        let fields: Vec<&str> = l.split(',').map(str::trim).collect();
        if fields.len() != header.len() {
            return Err(Fail(format!(
                "{shown}, line {line}: {} fields, but the header has {} columns",
                fields.len(),
                header.len()
            )));
        }
        let mut vals = Vec::with_capacity(fields.len());
        for (c, f) in fields.iter().enumerate() {
            let v: f64 = f.parse().map_err(|_| {
                Fail(format!(
                    "{shown}, line {line}, column {} (`{}`): `{f}` is not a number",
                    c + 1,
                    header[c]
                ))
            })?;
            vals.push(v);
        }
        rows.push((line, vals));
    }
    Ok(Csv {
        path: shown,
        header,
        rows,
    })
}

/// Column name of element `e` of a host variable.
fn column(base: &str, len: u32, e: u32) -> String {
    if len > 1 {
        format!("{base}[{e}]")
    } else {
        base.to_string()
    }
}

fn host_arrays(
    emu: &Emulator,
    role: Role,
    csv: &Csv,
    globals: &BTreeMap<String, f64>,
) -> Result<HostArrays, Fail> {
    let mut out = HostArrays::new(csv.rows.len());
    for (base, len, per_particle) in emu.host_vars(role) {
        let cols: Vec<Option<usize>> = (0..len)
            .map(|e| csv.header.iter().position(|h| *h == column(&base, len, e)))
            .collect();
        if cols.iter().all(Option::is_some) {
            let mut v = Vec::with_capacity(csv.rows.len() * len as usize);
            for (_, row) in &csv.rows {
                for c in cols.iter().flatten() {
                    v.push(row[*c]);
                }
            }
            out.values.insert(base, v);
        } else if !per_particle && len == 1 && globals.contains_key(&base) {
            out.values.insert(base.clone(), vec![globals[&base]]);
        } else {
            let missing: Vec<String> = (0..len)
                .filter(|&e| cols[e as usize].is_none())
                .map(|e| column(&base, len, e))
                .collect();
            let hint = if per_particle {
                String::new()
            } else {
                format!(" (or give `--param {base}=VALUE`)")
            };
            return Err(Fail(format!(
                "{}: missing column{} `{}`{hint}; the header has: {}",
                csv.path,
                if missing.len() > 1 { "s" } else { "" },
                missing.join("`, `"),
                csv.header.join(",")
            )));
        }
    }
    Ok(out)
}

#[allow(clippy::too_many_arguments)] // one per command-line option
fn emulate(
    file: &Path,
    i: &Path,
    j: &Path,
    params: &[String],
    defines: &[String],
    threads: usize,
    reference: bool,
    output: &Path,
) -> Result<(), Fail> {
    let p = load(file, defines)?;
    let emu = Emulator::new(&p).map_err(|e| Fail(format!("{}: {e}", file.display())))?;
    let declared: Vec<String> = p.interface.params.iter().map(|(n, _)| n.clone()).collect();
    let (mut set, mut globals) = (Vec::new(), BTreeMap::new());
    for a in params {
        let (n, v) = split_assign(a, "--param")?;
        let x: f64 = v
            .parse()
            .map_err(|_| Fail(format!("--param {n}: `{v}` is not a number")))?;
        if declared.contains(&n) {
            set.push((n, x));
        } else if emu
            .host_vars(Role::I)
            .iter()
            .chain(emu.host_vars(Role::J).iter())
            .any(|(b, len, per)| *b == n && !*per && *len == 1)
        {
            globals.insert(n, x);
        } else {
            return Err(Fail(format!(
                "--param {n}: pipeline {} has no parameter or all-particle value `{n}`; its \
                 parameters are: {}",
                p.name(),
                if declared.is_empty() {
                    "(none)".to_string()
                } else {
                    declared.join(", ")
                }
            )));
        }
    }
    let params = emu.params(&set).map_err(|e| Fail(e.to_string()))?;
    let (ci, cj) = (read_csv(i)?, read_csv(j)?);
    let hi = host_arrays(&emu, Role::I, &ci, &globals)?;
    let hj = host_arrays(&emu, Role::J, &cj, &globals)?;
    let evaluator = if reference {
        Evaluator::Reference
    } else {
        Evaluator::Fast { threads, block: 0 }
    };
    let out = emu
        .run(&hi, &hj, &params, evaluator)
        .map_err(|e| match &e {
            EmuError::Convert { role, particle, .. } => {
                let csv = if *role == "i" { &ci } else { &cj };
                let line = csv.rows.get(*particle).map_or(0, |r| r.0);
                Fail(format!("{}, line {line}: {e}", csv.path))
            }
            _ => Fail(e.to_string()),
        })?;
    let mut names = Vec::new();
    let mut cols: Vec<(&Vec<f64>, usize, usize)> = Vec::new();
    for (base, len, _) in emu.host_vars(Role::Result) {
        let v = out
            .host
            .values
            .get(&base)
            .ok_or_else(|| Fail(format!("internal error: no result `{base}`")))?;
        for e in 0..len {
            names.push(column(&base, len, e));
            cols.push((v, len as usize, e as usize));
        }
    }
    let mut text = names.join(",");
    text.push('\n');
    for ip in 0..out.host.n {
        let row: Vec<String> = cols
            .iter()
            .map(|(v, len, e)| format!("{:?}", v[ip * len + e]))
            .collect();
        text += &row.join(",");
        text.push('\n');
    }
    std::fs::write(output, text)
        .map_err(|e| Fail(format!("{}: cannot write: {e}", output.display())))?;
    Ok(())
}

fn emit(what: EmitCmd) -> Result<(), Fail> {
    use pgr::hdl;
    let (file, output, defines) = match &what {
        EmitCmd::Vhdl {
            file,
            output,
            defines,
        }
        | EmitCmd::Testbench {
            file,
            output,
            defines,
            ..
        } => (file, output, defines),
    };
    let p = load(file, defines)?;
    let design = hdl::emit_vhdl(&p).map_err(|e| {
        Fail(format!(
            "{}: no VHDL for pipeline {}: {e}",
            file.display(),
            p.name()
        ))
    })?;
    let wfail = |e: std::io::Error| Fail(format!("{}: cannot write: {e}", output.display()));
    design.write_to(output).map_err(wfail)?;
    if let EmitCmd::Testbench {
        runs,
        nj,
        seed,
        npipe,
        nvmp,
        ..
    } = what
    {
        if runs == 0 || nj == 0 {
            return Err(Fail("--runs and --nj must be at least 1".into()));
        }
        let name = p.name();
        let vfail = |e: hdl::HdlError| Fail(format!("{}: vectors: {e}", file.display()));
        let v = hdl::pipe_vectors(&p, runs, nj, seed).map_err(vfail)?;
        let pv = format!("{name}_pipe_vectors.txt");
        std::fs::write(output.join(&pv), hdl::pipe_vector_file(&p, &v)).map_err(wfail)?;
        let tb = hdl::pipe_testbench(&p, runs, nj, &pv);
        std::fs::write(output.join(format!("tb_{name}_pipe.vhd")), tb).map_err(wfail)?;
        let slots = (npipe * nvmp) as usize;
        if !(1..=256).contains(&slots) {
            return Err(Fail("--npipe x --nvmp must be 1 to 256 slots".into()));
        }
        let cv = format!("{name}_chip_vectors.txt");
        let text = hdl::chip_vector_file(&p, slots, nj, seed).map_err(vfail)?;
        std::fs::write(output.join(&cv), text).map_err(wfail)?;
        let tb = hdl::chip_testbench(&p, npipe, nvmp, slots, nj, &cv);
        std::fs::write(output.join(format!("tb_{name}_chip.vhd")), tb).map_err(wfail)?;
        println!(
            "{}: benches tb_{name}_pipe ({runs} runs x {nj} j) and tb_{name}_chip ({slots} slots x {nj} j) in {}",
            file.display(),
            output.display()
        );
    } else {
        println!(
            "{}: {} files, {} lines of VHDL in {} (latency {} clocks; top {})",
            file.display(),
            design.files.len(),
            design.lines(),
            output.display(),
            design.latency,
            design.chip
        );
    }
    Ok(())
}

fn run(cli: Cli) -> Result<(), Fail> {
    match cli.cmd {
        Cmd::Check { file, defines } => {
            let p = load(&file, &defines)?;
            println!(
                "{}: ok: pipeline {}, {} nodes, latency {} clocks",
                file.display(),
                p.name(),
                p.nodes.len(),
                p.timing().latency
            );
            Ok(())
        }
        Cmd::Info {
            file,
            defines,
            interface,
        } => {
            let p = load(&file, &defines)?;
            print!("{}", p.info());
            if interface {
                print!("{}", p.interface.to_text());
            }
            Ok(())
        }
        Cmd::Emit { what } => emit(what),
        Cmd::Emulate {
            file,
            i,
            j,
            params,
            defines,
            threads,
            reference,
            output,
        } => emulate(
            &file, &i, &j, &params, &defines, threads, reference, &output,
        ),
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(Fail(msg)) => {
            eprintln!("{}", msg.trim_end());
            ExitCode::from(1)
        }
    }
}
