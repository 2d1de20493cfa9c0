//! The PGDL parser: tokens (after macro expansion) to the [`ast`](super::ast).

use std::collections::{BTreeMap, HashMap};

use super::ast::{Call, ConstDecl, ConstValue, Decl, Item, ParamDecl, Program, Role, ScaleDecl};
use super::diag::{ErrorKind, Span};
use super::expr::{Expr, ExprParser};
use super::lexer::{Tok, Token};
use crate::format::{Fix, Float, Format, Log};

type PResult<T> = Result<T, (ErrorKind, Span)>;

/// Expand the object-like macros of `toks` (C semantics: a macro is expanded where it is
/// used, with the definitions seen so far; a token from a macro body takes the span of the
/// use). Returns the expanded tokens and the macros with their definition spans.
///
/// `overrides` are definitions given from outside (like `cc -D`): they take the place of
/// the file's `#define` of the same name, or are defined first if the file has none.
pub fn expand_macros(
    toks: Vec<Token>,
    overrides: &[(String, Vec<Token>)],
) -> PResult<(Vec<Token>, BTreeMap<String, Span>)> {
    let mut defs: HashMap<String, Vec<Token>> = overrides.iter().cloned().collect();
    let mut spans = BTreeMap::new();
    let mut out = Vec::with_capacity(toks.len());
    for t in toks {
        match t.tok {
            Tok::Define(name, span, _)
                if defs.contains_key(&name) && !spans.contains_key(&name) =>
            {
                // overridden from outside
                spans.insert(name, span);
            }
            Tok::Define(name, span, body) => {
                if spans.contains_key(&name) {
                    return Err((
                        ErrorKind::BadDirective {
                            message: format!("macro `{name}` is defined twice"),
                            expected: "each `#define` name once".into(),
                        },
                        span,
                    ));
                }
                spans.insert(name.clone(), span);
                defs.insert(name, body);
            }
            Tok::Ident(ref name) if defs.contains_key(name) => {
                let mut active = Vec::new();
                expand_one(name, t.span, &defs, &mut active, &mut out)?;
            }
            _ => out.push(t),
        }
    }
    Ok((out, spans))
}

/// The most tokens a file may expand to (a guard against macros that double at each level).
const MAX_TOKENS: usize = 1 << 20;

fn expand_one(
    name: &str,
    use_span: Span,
    defs: &HashMap<String, Vec<Token>>,
    active: &mut Vec<String>,
    out: &mut Vec<Token>,
) -> PResult<()> {
    if active.iter().any(|a| a == name) {
        return Err((ErrorKind::RecursiveMacro(name.to_string()), use_span));
    }
    if active.len() > 64 {
        return Err((
            ErrorKind::BadValue(format!("macro `{name}` nests more than 64 deep")),
            use_span,
        ));
    }
    active.push(name.to_string());
    for bt in defs.get(name).map(Vec::as_slice).unwrap_or(&[]) {
        match &bt.tok {
            Tok::Ident(n) if defs.contains_key(n) => expand_one(n, use_span, defs, active, out)?,
            _ if out.len() >= MAX_TOKENS => {
                return Err((
                    ErrorKind::BadValue(format!(
                        "macro expansion exceeds {MAX_TOKENS} tokens (at `{name}`); expected macros that expand to a reasonable size"
                    )),
                    use_span,
                ));
            }
            tok => out.push(Token {
                tok: tok.clone(),
                span: use_span,
            }),
        }
    }
    active.pop();
    Ok(())
}

/// Parse expanded tokens into a program.
pub fn parse_tokens(toks: &[Token]) -> PResult<Program> {
    let mut p = Parser { toks, pos: 0 };
    let mut items = Vec::new();
    while p.pos < toks.len() {
        items.push(p.item()?);
    }
    Ok(Program { items })
}

struct Parser<'a> {
    toks: &'a [Token],
    pos: usize,
}

impl Parser<'_> {
    fn peek(&self) -> Option<&Tok> {
        self.toks.get(self.pos).map(|t| &t.tok)
    }

    fn span_here(&self) -> Span {
        match self.toks.get(self.pos) {
            Some(t) => t.span,
            None => self
                .toks
                .last()
                .map(|t| Span::new(t.span.end, t.span.end + 1))
                .unwrap_or_default(),
        }
    }

    fn prev_end(&self) -> usize {
        self.pos
            .checked_sub(1)
            .and_then(|i| self.toks.get(i))
            .map_or(0, |t| t.span.end)
    }

    fn found(&self) -> String {
        self.peek()
            .map_or("the end of the file".into(), Tok::describe)
    }

    fn err<T>(&self, expected: &str) -> PResult<T> {
        Err((
            ErrorKind::Syntax {
                expected: expected.into(),
                found: self.found(),
            },
            self.span_here(),
        ))
    }

    fn is(&self, p: &str) -> bool {
        matches!(self.peek(), Some(Tok::Punct(q)) if *q == p)
    }

    fn eat(&mut self, p: &str) -> bool {
        if self.is(p) {
            self.pos += 1;
            true
        } else {
            false
        }
    }

    fn expect(&mut self, p: &str) -> PResult<()> {
        if self.eat(p) {
            Ok(())
        } else {
            self.err(&format!("`{p}`"))
        }
    }

    fn ident(&mut self, what: &str) -> PResult<(String, Span)> {
        match self.peek() {
            Some(Tok::Ident(n)) => {
                let r = (n.clone(), self.span_here());
                self.pos += 1;
                Ok(r)
            }
            _ => self.err(what),
        }
    }

    fn expr(&mut self) -> PResult<(Expr, Span)> {
        let start = self.span_here();
        let mut ep = ExprParser {
            depth: 0,
            toks: self.toks,
            pos: self.pos,
        };
        let e = ep.expr()?;
        self.pos = ep.pos;
        Ok((e, Span::new(start.start, self.prev_end())))
    }

    /// A compile-time integer in `lo..=hi`.
    fn int(&mut self, what: &str, lo: i64, hi: i64) -> PResult<(i64, Span)> {
        let (e, span) = self.expr()?;
        let v = const_int(&e, what, lo, hi).map_err(|k| (k, span))?;
        Ok((v, span))
    }

    fn item(&mut self) -> PResult<Item> {
        let start = self.span_here();
        match self.peek().cloned() {
            Some(Tok::Directive(d)) => {
                self.pos += 1;
                self.directive(&d, start)
            }
            Some(Tok::Ident(name)) if matches!(self.toks.get(self.pos + 1).map(|t| &t.tok), Some(Tok::Punct("("))) => {
                self.pos += 2;
                let mut args = Vec::new();
                if !self.eat(")") {
                    loop {
                        args.push(self.expr()?);
                        if self.eat(")") {
                            break;
                        }
                        if !self.is(",") {
                            return self.err("`,` or `)` in the argument list");
                        }
                        self.pos += 1;
                    }
                }
                self.expect(";")?;
                Ok(Item::Call(Call { name, name_span: start, args, span: Span::new(start.start, self.prev_end()) }))
            }
            _ => self.err("a directive (`/NPIPE`, `/NVMP`, `/MEM`, `/REG`, `/SCALE`, `/CONST`, `/PARAM`), a `#define` or a primitive call"),
        }
    }

    fn directive(&mut self, d: &str, start: Span) -> PResult<Item> {
        let item = match d {
            "NPIPE" | "NVMP" => {
                let (v, span) = self.int(&format!("the count of /{d}"), 1, 1 << 20)?;
                if d == "NPIPE" {
                    Item::Npipe(v as u32, span)
                } else {
                    Item::Nvmp(v as u32, span)
                }
            }
            "MEM" | "REG" => Item::Decl(self.decl(d, start)?),
            "SCALE" => {
                let (name, name_span) = self.ident("the name of a declared variable")?;
                let len = self.opt_len()?;
                self.expect(":")?;
                let (scale, _) = self.expr()?;
                let offset = if self.eat(",") {
                    Some(self.expr()?.0)
                } else {
                    None
                };
                Item::Scale(ScaleDecl {
                    name,
                    name_span,
                    len,
                    scale,
                    offset,
                    span: start,
                })
            }
            "CONST" => {
                let (name, name_span) = self.ident("the name of the constant")?;
                self.expect("=")?;
                let value = if matches!(self.peek(), Some(Tok::Ident(n)) if n == "bits") {
                    self.pos += 1;
                    self.expect("(")?;
                    let v = match self.peek() {
                        Some(Tok::Int(v)) => *v,
                        _ => return self.err("an integer bit pattern such as `0x9700`"),
                    };
                    self.pos += 1;
                    self.expect(")")?;
                    ConstValue::Bits(v)
                } else {
                    let (e, span) = self.expr()?;
                    let v = e.eval(&BTreeMap::new()).map_err(|m| {
                        (ErrorKind::BadValue(format!("{m}; a /CONST value must be a compile-time number (macros are expanded, /PARAM values are not)")), span)
                    })?;
                    ConstValue::Value(v)
                };
                self.expect(":")?;
                let (format, _, format_span) = self.format()?;
                Item::Const(ConstDecl {
                    name,
                    name_span,
                    value,
                    format,
                    format_span,
                    span: start,
                })
            }
            "PARAM" => {
                let (name, name_span) = self.ident("the name of the parameter")?;
                self.expect("=")?;
                let (e, span) = self.expr()?;
                let default = e.eval(&BTreeMap::new()).map_err(|m| {
                    (
                        ErrorKind::BadValue(format!(
                            "{m}; a /PARAM default must be a compile-time number"
                        )),
                        span,
                    )
                })?;
                Item::Param(ParamDecl {
                    name,
                    name_span,
                    default,
                    span: start,
                })
            }
            other => {
                return Err((
                    ErrorKind::BadDirective {
                        message: format!("unknown directive `/{other}`"),
                        expected: "one of /NPIPE, /NVMP, /MEM, /REG, /SCALE, /CONST, /PARAM".into(),
                    },
                    start,
                ));
            }
        };
        if !self.is(";") {
            return self.err(&format!("`;` ending the /{d} directive"));
        }
        self.pos += 1;
        Ok(item)
    }

    fn opt_len(&mut self) -> PResult<Option<(u32, Span)>> {
        if self.eat("[") {
            let (v, span) = self.int("a vector length", 1, 1024)?;
            self.expect("]")?;
            Ok(Some((v as u32, span)))
        } else {
            Ok(None)
        }
    }

    fn decl(&mut self, d: &str, start: Span) -> PResult<Decl> {
        let (name, name_span) = self.ident("the name of the variable")?;
        let len = self.opt_len()?.map_or(1, |(v, _)| v);
        let arrow_span = self.span_here();
        let role = if self.eat("<=") {
            if d == "MEM" { Role::J } else { Role::I }
        } else if self.eat("=>") {
            if d == "MEM" {
                return Err((
                    ErrorKind::BadDirective {
                        message: "a /MEM variable is a j-particle input and cannot be a result".into(),
                        expected: "`/MEM name <= host : format;` (results are `/REG name => host : format;`)".into(),
                    },
                    arrow_span,
                ));
            }
            Role::Result
        } else {
            return self.err("`<=` (an input) or `=>` (a result)");
        };
        let host_start = self.span_here();
        let (mut host, _) = self.ident("the host-side name, such as `x[]` or `eps2`")?;
        while self.eat("[") {
            self.expect("]")?;
            host.push_str("[]");
        }
        let host_span = Span::new(host_start.start, self.prev_end());
        self.expect(":")?;
        let (format, unsigned, format_span) = self.format()?;
        Ok(Decl {
            role,
            name,
            name_span,
            len,
            host,
            host_span,
            format,
            unsigned,
            format_span,
            span: start,
        })
    }

    /// A format; `ufix(N)` is `fix(N)` converted on the host as an unsigned integer
    /// (PGPG's `ufix`), `pfloat(E, M)` is `float(E, M)` whose host values must be strictly
    /// positive (progrape: a smoothing length); both reported by the flag.
    fn format(&mut self) -> PResult<(Format, bool, Span)> {
        let (kind, kspan) =
            self.ident("a format: fix(N), ufix(N), log(N, F), float(E, M) or pfloat(E, M)")?;
        let unsigned = kind == "ufix" || kind == "pfloat";
        let kind = match kind.as_str() {
            "ufix" => "fix".to_string(),
            "pfloat" => "float".to_string(),
            _ => kind,
        };
        if !matches!(kind.as_str(), "fix" | "log" | "float") {
            return Err((
                ErrorKind::Syntax {
                    expected: "a format: fix(N), ufix(N), log(N, F), float(E, M) or pfloat(E, M)"
                        .into(),
                    found: format!("`{kind}`"),
                },
                kspan,
            ));
        }
        self.expect("(")?;
        let (a, _) = self.int("a format width", 0, 1 << 16)?;
        let b = if self.eat(",") {
            Some(self.int("a format width", 0, 1 << 16)?.0)
        } else {
            None
        };
        self.expect(")")?;
        let span = Span::new(kspan.start, self.prev_end());
        let made = match (kind.as_str(), b) {
            ("fix", None) => Fix::new(a as u32).map(Format::Fix),
            ("log", Some(b)) => Log::new(a as u32, b as u32).map(Format::Log),
            ("float", Some(b)) => Float::new(a as u32, b as u32).map(Format::Float),
            _ => {
                return Err((
                    ErrorKind::BadFormat(format!(
                        "`{kind}` takes {}; expected fix(N), log(N, F) or float(E, M)",
                        if kind == "fix" {
                            "one width"
                        } else {
                            "two widths"
                        }
                    )),
                    span,
                ));
            }
        };
        made.map(|f| (f, unsigned, span))
            .map_err(|e| (ErrorKind::BadFormat(e.to_string()), span))
    }
}

/// Evaluate a compile-time integer expression, checking its range.
pub fn const_int(e: &Expr, what: &str, lo: i64, hi: i64) -> Result<i64, ErrorKind> {
    let v = e.eval(&BTreeMap::new()).map_err(|m| {
        ErrorKind::BadValue(format!("{m}; expected {what}, a compile-time integer (macros are expanded, /PARAM values are not)"))
    })?;
    if v.fract() != 0.0 || !v.is_finite() {
        return Err(ErrorKind::BadValue(format!(
            "expected {what}, an integer, found {v}"
        )));
    }
    if v < lo as f64 || v > hi as f64 {
        return Err(ErrorKind::BadValue(format!(
            "expected {what} in {lo}..={hi}, found {v}"
        )));
    }
    Ok(v as i64)
}
