//! The PGDL front end: lexer, macro expansion, parser, checks and the primitive catalogue.
//!
//! # The language accepted
//!
//! The seed's Fig. 2 (PROGRAPE-3's gravity pipeline) and PGR's own gravity demo for
//! PROGRAPE-4 (`thamada/PROGRAPE-LinuxDriver`
//! `progrape/demo/grav1/pgr/ISE_PROJECT/list.Gravsample`) parse as they are written
//! there, plus a few declarations of ours for host parameters and constants:
//!
//! ```text
//! // comments: // to the end of the line, or /* ... */
//! #define NPOS 32                     // object-like C macros, expanded where used
//! #define xscale (pow(2.0,(double)NPOS)/xsize)
//! /NPIPE 16;                          // physical pipelines per chip
//! /NVMP 1;                            // i-particles per physical pipeline
//! /PARAM xsize = 2.0;                 // a host parameter scales may use (ours)
//! /MEM xj[3] <= x[] : fix(NPOS);      // j-variable (from the j-memory)
//! /REG xi[3] <= x[] : fix(NPOS);      // i-variable (in a register)
//! /REG sx[3] => a[] : fix(NACC);      // result (an accumulator register)
//! /SCALE xj[3] : xscale;              // device = host * scale (inputs), host = device * scale (results)
//! /SCALE xi[3] : xscale, -xmin;       // optional offset: device = (host + offset) * scale (ours)
//! /CONST fofs = bits(0x9700) : log(17, 8);  // a constant bit pattern, or `= value` (ours)
//! pg_fix_addsub(SUB, xi, xj, xij, NPOS, 3);  // one primitive call per line
//! pg_log_unsigned_add_itp(x2[0], x2[1], x2y2, NLOG, NMAN, 9, NCUT);  // element access
//! ```
//!
//! Formats are `fix(N)`, `ufix(N)` (a declaration only: `fix(N)` that the host fills with
//! an unsigned integer, PGPG's `ufix` for positions), `pfloat(E, M)` (a declaration only:
//! `float(E, M)` whose host values must be strictly positive, e.g. a smoothing length; the
//! host conversion refuses `v <= 0`), `log(N, F)` (N bits in all, F fractional bits of the log) and
//! `float(E, M)` (exponent and stored mantissa widths, as [`crate::format::Float`]
//! writes them; the primitives take PGR's `NFLO, NMAN` = total width and mantissa).
//! A call naming a vector variable applies element by element; scalars broadcast. Calls
//! may come in any order; the data flow must be acyclic. See [`catalog`] for the
//! primitives and their arguments.

pub mod ast;
pub mod catalog;
mod check;
pub mod diag;
pub mod expr;
pub mod lexer;
pub mod parser;

pub use diag::{Error, ErrorKind, Span};

use crate::ir::Pipeline;

/// Parse and check PGDL source `src`; `name` is used in messages and, without its
/// directory and extension, as the pipeline's name.
pub fn parse_str(name: &str, src: &str) -> Result<Pipeline, Error> {
    parse_str_with(name, src, &[])
}

/// [`parse_str`] with macro definitions given from outside, like `cc -D NAME=VALUE`: each
/// replaces the file's `#define` of that name (for sweeps, e.g. `("NMAN", "23")`).
pub fn parse_str_with(name: &str, src: &str, macros: &[(&str, &str)]) -> Result<Pipeline, Error> {
    let mut overrides = Vec::new();
    for (n, v) in macros {
        let body = lexer::lex(v).map_err(|(k, _)| {
            Error::nowhere(ErrorKind::BadValue(format!("macro {n} = `{v}`: {k}")), name)
        })?;
        overrides.push((n.to_string(), body));
    }
    let stem = std::path::Path::new(name)
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or(name)
        .to_string();
    let toks = lexer::lex(src).map_err(|(k, s)| Error::at(k, name, src, s))?;
    let (toks, _macros) =
        parser::expand_macros(toks, &overrides).map_err(|(k, s)| Error::at(k, name, src, s))?;
    let prog = parser::parse_tokens(&toks).map_err(|(k, s)| Error::at(k, name, src, s))?;
    check::build(&stem, name, src, &prog)
}

/// Read, parse and check a PGDL file.
pub fn parse_file(path: impl AsRef<std::path::Path>) -> Result<Pipeline, Error> {
    parse_file_with(path, &[])
}

/// [`parse_file`] with macro definitions given from outside (see [`parse_str_with`]).
pub fn parse_file_with(
    path: impl AsRef<std::path::Path>,
    macros: &[(&str, &str)],
) -> Result<Pipeline, Error> {
    let path = path.as_ref();
    let shown = path.display().to_string();
    let src = std::fs::read_to_string(path).map_err(|e| {
        Error::nowhere(
            ErrorKind::Io {
                path: shown.clone(),
                message: e.to_string(),
            },
            &shown,
        )
    })?;
    parse_str_with(&shown, &src, macros)
}
