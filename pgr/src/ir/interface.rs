//! The host interface of a pipeline: its i-variables, j-variables and results with formats,
//! host-side scales and their packing into bus words.
//!
//! # Host-side scale
//!
//! For an input, the host converts `(value + offset) * scale` to the device format (offset
//! 0 when not given; PGPG's `xoffset`, `thamada/pgpg` `src/pgpg1.0/list/list.g5.man8cut6.np1x1_22`).
//! For a result, the host reads `device_value * scale`. Scales and offsets are expressions
//! over the pipeline's `/PARAM`s, evaluated with [`Interface::param_values`] or with values
//! the host sets at run time (GRAPE's `set_range`).
//!
//! # Packing rule
//!
//! The variables of one role (i, j or results) are laid out in declaration order, and
//! a vector in element order, into words of `W` bits (32 or 64), from bit 0 upwards:
//! * an element of width `w <= W` goes at the current bit position if it fits in the
//!   current word, and otherwise at bit 0 of the next word (it never straddles words);
//! * an element wider than `W` starts at bit 0 of a fresh word and takes `ceil(w / W)`
//!   whole words, low bits first; the next element starts on a fresh word.
//!
//! # Text form
//!
//! [`Interface::to_text`] writes one record per line, fields separated by tabs (shown
//! as `→` here):
//!
//! ```text
//! pgr-interface → 1
//! name → gravity_g5
//! npipe → 16
//! nvmp → 1
//! param → xsize → 2.0
//! var → j → xj → 3 → x[] → fix(32) → (pow(2.0, 32.0) / xsize) → -
//! end
//! ```
//!
//! A `var` line holds role (`i`, `j`, `result`), name, length, host name, format, scale
//! and offset (`-` for none). Numbers use Rust's round-trip formatting, so
//! [`Interface::from_text`] gives back an equal value.

use std::collections::BTreeMap;

use super::Role;
use crate::format::{Fix, Float, Format, Log};
use crate::pgdl::expr::Expr;

/// One interface variable.
#[derive(Clone, Debug, PartialEq)]
pub struct IfaceVar {
    /// i, j or result.
    pub role: Role,
    /// The pipeline-side name (`xi`).
    pub name: String,
    /// The host-side name as declared (`x[]`, `eps2`): `x[]` with `len` 3 is a 3-vector
    /// per particle; a name without `[]` is one value for all particles.
    pub host: String,
    /// Vector length.
    pub len: u32,
    /// The device format.
    pub format: Format,
    /// The host's sign restriction: for `ufix(N)` the host converts to an unsigned
    /// integer (`0 <= v < 2^N`, as GRAPE's positions); for `pfloat(E, M)` it refuses every
    /// value that is not strictly positive (`v <= 0`, or so small it flushes to zero), as
    /// a smoothing length must be. Otherwise the signed range of the format.
    pub unsigned: bool,
    /// The scale (1 when not declared).
    pub scale: Expr,
    /// The offset added before scaling (inputs only).
    pub offset: Option<Expr>,
}

/// The interface of a pipeline.
#[derive(Clone, Debug, PartialEq)]
pub struct Interface {
    /// The pipeline's name.
    pub name: String,
    /// `/NPIPE`: physical pipelines per chip.
    pub npipe: u32,
    /// `/NVMP`: i-particles served by each physical pipeline in turn.
    pub nvmp: u32,
    /// `/PARAM`s with their defaults, in declaration order.
    pub params: Vec<(String, f64)>,
    /// The variables in declaration order.
    pub vars: Vec<IfaceVar>,
}

/// Where one element sits in the bus words.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Slot {
    /// The variable.
    pub var: String,
    /// The element (0 for a scalar).
    pub elem: u32,
    /// First word.
    pub word: u32,
    /// Lowest bit in that word.
    pub bit: u32,
    /// Width in bits.
    pub width: u32,
}

/// The packing of one role's variables into words.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Packing {
    /// Word width, 32 or 64.
    pub word_bits: u32,
    /// Words per particle.
    pub words: u32,
    /// Every element's place.
    pub slots: Vec<Slot>,
}

/// A malformed interface text.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("interface text, line {line}: {message}")]
pub struct InterfaceError {
    /// The line (1-based).
    pub line: usize,
    /// What is wrong.
    pub message: String,
}

impl IfaceVar {
    /// The scale and the offset (0 when none) with the parameter values `params`
    /// (start from [`Interface::param_values`] and change what the host sets).
    pub fn scale_at(&self, params: &BTreeMap<String, f64>) -> Result<(f64, f64), String> {
        let scale = self.scale.eval(params)?;
        let offset = match &self.offset {
            Some(o) => o.eval(params)?,
            None => 0.0,
        };
        if !scale.is_finite() || !offset.is_finite() {
            return Err(format!(
                "the scale of `{}` is {scale} and its offset {offset}; expected finite numbers",
                self.name
            ));
        }
        Ok((scale, offset))
    }
}

impl Interface {
    /// The variables of one role.
    pub fn vars_of(&self, role: Role) -> impl Iterator<Item = &IfaceVar> {
        self.vars.iter().filter(move |v| v.role == role)
    }

    /// A variable by its pipeline-side name.
    pub fn var(&self, name: &str) -> Option<&IfaceVar> {
        self.vars.iter().find(|v| v.name == name)
    }

    /// The parameters with their default values.
    pub fn param_values(&self) -> BTreeMap<String, f64> {
        self.params.iter().cloned().collect()
    }

    /// The packing of `role`'s variables into `word_bits`-bit words (see the module
    /// documentation for the rule).
    pub fn packing(&self, role: Role, word_bits: u32) -> Packing {
        let w = word_bits.max(1);
        let mut slots = Vec::new();
        let (mut word, mut bit) = (0u32, 0u32);
        for v in self.vars_of(role) {
            let width = v.format.width();
            for elem in 0..v.len {
                if width > w {
                    if bit > 0 {
                        word += 1;
                        bit = 0;
                    }
                    slots.push(Slot {
                        var: v.name.clone(),
                        elem,
                        word,
                        bit: 0,
                        width,
                    });
                    word += width.div_ceil(w);
                } else {
                    if bit + width > w {
                        word += 1;
                        bit = 0;
                    }
                    slots.push(Slot {
                        var: v.name.clone(),
                        elem,
                        word,
                        bit,
                        width,
                    });
                    bit += width;
                    if bit == w {
                        word += 1;
                        bit = 0;
                    }
                }
            }
        }
        let words = word + u32::from(bit > 0);
        Packing {
            word_bits: w,
            words,
            slots,
        }
    }

    /// The text form (see the module documentation).
    pub fn to_text(&self) -> String {
        let mut s = String::from("pgr-interface\t1\n");
        s += &format!(
            "name\t{}\nnpipe\t{}\nnvmp\t{}\n",
            self.name, self.npipe, self.nvmp
        );
        for (n, v) in &self.params {
            s += &format!("param\t{n}\t{v:?}\n");
        }
        for v in &self.vars {
            let role = match v.role {
                Role::I => "i",
                Role::J => "j",
                Role::Result => "result",
            };
            let off = v
                .offset
                .as_ref()
                .map_or("-".to_string(), ToString::to_string);
            let fmt = match (v.unsigned, v.format) {
                (true, Format::Fix(f)) => format!("u{f}"),
                (true, Format::Float(f)) => format!("p{f}"),
                (_, f) => f.to_string(),
            };
            s += &format!(
                "var\t{role}\t{}\t{}\t{}\t{}\t{}\t{off}\n",
                v.name, v.len, v.host, fmt, v.scale
            );
        }
        s += "end\n";
        s
    }

    /// Read the text form back.
    pub fn from_text(text: &str) -> Result<Interface, InterfaceError> {
        let mut iface = Interface {
            name: String::new(),
            npipe: 1,
            nvmp: 1,
            params: Vec::new(),
            vars: Vec::new(),
        };
        let mut lines = text.lines().enumerate();
        let err = |line: usize, message: String| InterfaceError {
            line: line + 1,
            message,
        };
        match lines.next() {
            Some((_, "pgr-interface\t1")) => {}
            _ => return Err(err(0, "expected the header `pgr-interface<TAB>1`".into())),
        }
        let mut ended = false;
        for (i, line) in lines {
            if ended {
                return Err(err(i, "text after `end`".into()));
            }
            let f: Vec<&str> = line.split('\t').collect();
            let num = |s: &str| {
                s.parse::<u32>()
                    .map_err(|_| err(i, format!("expected a count, found `{s}`")))
            };
            match f.as_slice() {
                ["name", n] => iface.name = n.to_string(),
                ["npipe", n] => iface.npipe = num(n)?,
                ["nvmp", n] => iface.nvmp = num(n)?,
                ["param", n, v] => {
                    let v = v
                        .parse::<f64>()
                        .map_err(|_| err(i, format!("expected a number, found `{v}`")))?;
                    iface.params.push((n.to_string(), v));
                }
                ["var", role, name, len, host, format, scale, offset] => {
                    let role = match *role {
                        "i" => Role::I,
                        "j" => Role::J,
                        "result" => Role::Result,
                        r => {
                            return Err(err(
                                i,
                                format!("expected a role i, j or result, found `{r}`"),
                            ));
                        }
                    };
                    let signed = |p: char, kind: &str| {
                        format.strip_prefix(p).filter(|f| f.starts_with(kind))
                    };
                    let (format, unsigned) =
                        match signed('u', "fix(").or_else(|| signed('p', "float(")) {
                            Some(f) => (parse_format(f).map_err(|m| err(i, m))?, true),
                            None => (parse_format(format).map_err(|m| err(i, m))?, false),
                        };
                    let scale = Expr::parse_text(scale).map_err(|m| err(i, m))?;
                    let offset = if *offset == "-" {
                        None
                    } else {
                        Some(Expr::parse_text(offset).map_err(|m| err(i, m))?)
                    };
                    iface.vars.push(IfaceVar {
                        role,
                        name: name.to_string(),
                        host: host.to_string(),
                        len: num(len)?,
                        format,
                        unsigned,
                        scale,
                        offset,
                    });
                }
                ["end"] => ended = true,
                _ => return Err(err(i, format!("unrecognised record `{line}`"))),
            }
        }
        if !ended {
            return Err(err(text.lines().count(), "missing `end`".into()));
        }
        Ok(iface)
    }
}

/// Parse a format as [`Format`]'s `Display` writes it: `fix(32)`, `log(17, 8)`,
/// `float(8, 16)`.
pub fn parse_format(s: &str) -> Result<Format, String> {
    let bad =
        || format!("expected a format such as fix(32), log(17, 8) or float(8, 16), found `{s}`");
    let (kind, rest) = s.split_once('(').ok_or_else(bad)?;
    let inner = rest.strip_suffix(')').ok_or_else(bad)?;
    let nums: Vec<u32> = inner
        .split(',')
        .map(|p| p.trim().parse::<u32>())
        .collect::<Result<_, _>>()
        .map_err(|_| bad())?;
    let made = match (kind.trim(), nums.as_slice()) {
        ("fix", [n]) => Fix::new(*n).map(Format::Fix),
        ("log", [n, f]) => Log::new(*n, *f).map(Format::Log),
        ("float", [e, m]) => Float::new(*e, *m).map(Format::Float),
        _ => return Err(bad()),
    };
    made.map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn var(role: Role, name: &str, len: u32, format: Format) -> IfaceVar {
        IfaceVar {
            role,
            name: name.into(),
            host: format!("{name}[]"),
            len,
            format,
            unsigned: false,
            scale: Expr::Num(1.0),
            offset: None,
        }
    }

    #[test]
    fn packing_rule() {
        let fix32 = Format::Fix(Fix::new(32).unwrap());
        let log17 = Format::Log(Log::new(17, 8).unwrap());
        let fix64 = Format::Fix(Fix::new(64).unwrap());
        let iface = Interface {
            name: "t".into(),
            npipe: 1,
            nvmp: 1,
            params: vec![],
            vars: vec![
                var(Role::J, "xj", 3, fix32),
                var(Role::J, "mj", 1, log17),
                var(Role::Result, "sx", 3, fix64),
            ],
        };
        let p = iface.packing(Role::J, 32);
        assert_eq!(p.words, 4);
        assert_eq!((p.slots[3].word, p.slots[3].bit), (3, 0));
        let p = iface.packing(Role::J, 64);
        assert_eq!(p.words, 2, "{p:?}");
        assert_eq!((p.slots[1].word, p.slots[1].bit), (0, 32));
        assert_eq!((p.slots[2].word, p.slots[2].bit), (1, 0));
        assert_eq!((p.slots[3].word, p.slots[3].bit), (1, 32));
        let p = iface.packing(Role::Result, 32);
        assert_eq!(p.words, 6);
        assert_eq!(p.slots[1].word, 2);
        assert_eq!(iface.packing(Role::I, 64).words, 0);
    }

    #[test]
    fn formats_parse_back() {
        for s in ["fix(32)", "log(17, 8)", "float(8, 16)"] {
            assert_eq!(parse_format(s).unwrap().to_string(), s);
        }
        assert!(parse_format("fix(0)").is_err());
        assert!(parse_format("flt(1)").is_err());
        assert!(parse_format("log(17)").is_err());
    }

    #[test]
    fn malformed_text_is_refused() {
        assert!(Interface::from_text("nope").is_err());
        assert!(Interface::from_text("pgr-interface\t1\nname\tx\n").is_err());
        let e = Interface::from_text("pgr-interface\t1\nvar\tk\ta\t1\ta\tfix(3)\t1.0\t-\nend\n")
            .unwrap_err();
        assert_eq!(e.line, 2);
        assert!(e.message.contains("role"), "{e}");
    }
}
