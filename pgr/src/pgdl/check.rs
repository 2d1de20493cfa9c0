//! Semantic checks: from the syntax tree to a checked [`Pipeline`].

use std::collections::HashMap;

use super::ast::{Call, ConstValue, Decl, Item, Program, Role};
use super::catalog::{self, ArgKind, BuildError, CallArgs, PrimOp, Signature};
use super::diag::{Error, ErrorKind, Span, suggest};
use super::expr::Expr;
use super::parser::const_int;
use crate::ir::{IfaceVar, Interface, Node, NodeId, NodeKind, Pipeline};

struct Ctx<'a> {
    file: &'a str,
    src: &'a str,
}

impl Ctx<'_> {
    fn err(&self, kind: ErrorKind, span: Span) -> Error {
        Error::at(kind, self.file, self.src, span)
    }

    fn line(&self, span: Span) -> usize {
        self.src[..span.start.min(self.src.len())]
            .matches('\n')
            .count()
            + 1
    }
}

/// What a name in the data flow refers to.
#[derive(Clone, Debug)]
struct Var {
    len: u32,
    /// Node per element (filled when the defining call is processed).
    nodes: Vec<NodeId>,
    line: usize,
    is_result: bool,
}

/// A call with its arguments sorted out.
struct Resolved<'a> {
    call: &'a Call,
    sig: &'static Signature,
    selector: Option<String>,
    ints: Vec<(Option<i64>, usize)>,
    /// (name, element, arg position)
    inputs: Vec<(String, Option<u32>, usize)>,
    output: (String, usize),
}

/// Check a program and build its pipeline.
pub fn build(name: &str, file: &str, src: &str, prog: &Program) -> Result<Pipeline, Error> {
    let cx = Ctx { file, src };
    let mut npipe = None;
    let mut nvmp = None;
    let mut params: Vec<(String, f64)> = Vec::new();
    let mut decls: Vec<&Decl> = Vec::new();
    let mut vars: HashMap<String, Var> = HashMap::new();
    let mut nodes: Vec<Node> = Vec::new();
    let mut iface_vars: Vec<IfaceVar> = Vec::new();
    let mut scales: HashMap<String, (Expr, Option<Expr>)> = HashMap::new();

    let define =
        |vars: &mut HashMap<String, Var>, name: &str, span: Span, v: Var| -> Result<(), Error> {
            if let Some(old) = vars.get(name) {
                return Err(cx.err(
                    ErrorKind::Redefined {
                        name: name.into(),
                        first_line: old.line,
                    },
                    span,
                ));
            }
            vars.insert(name.to_string(), v);
            Ok(())
        };

    // Pass 1: directives.
    for item in &prog.items {
        match item {
            Item::Npipe(v, span) | Item::Nvmp(v, span) => {
                let (slot, d) = if matches!(item, Item::Npipe(..)) {
                    (&mut npipe, "NPIPE")
                } else {
                    (&mut nvmp, "NVMP")
                };
                if slot.is_some() {
                    return Err(cx.err(
                        ErrorKind::BadDirective {
                            message: format!("/{d} is given twice"),
                            expected: format!("one /{d} per file"),
                        },
                        *span,
                    ));
                }
                *slot = Some(*v);
            }
            Item::Param(p) => {
                if params.iter().any(|(n, _)| *n == p.name) {
                    return Err(cx.err(
                        ErrorKind::BadDirective {
                            message: format!("parameter `{}` is declared twice", p.name),
                            expected: "each /PARAM once".into(),
                        },
                        p.name_span,
                    ));
                }
                params.push((p.name.clone(), p.default));
            }
            Item::Decl(d) => {
                let line = cx.line(d.name_span);
                define(
                    &mut vars,
                    &d.name,
                    d.name_span,
                    Var {
                        len: d.len,
                        nodes: Vec::new(),
                        line,
                        is_result: d.role == Role::Result,
                    },
                )?;
                if d.role != Role::Result {
                    let v = vars.get_mut(&d.name).map(|v| &mut v.nodes);
                    let mut ids = Vec::new();
                    for e in 0..d.len {
                        ids.push(nodes.len());
                        nodes.push(Node {
                            kind: NodeKind::Input { role: d.role },
                            var: d.name.clone(),
                            elem: (d.len > 1).then_some(e),
                            format: d.format,
                            latency: 0,
                            inputs: Vec::new(),
                            line,
                        });
                    }
                    if let Some(v) = v {
                        *v = ids;
                    }
                }
                decls.push(d);
            }
            Item::Const(c) => {
                let line = cx.line(c.name_span);
                let id = nodes.len();
                define(
                    &mut vars,
                    &c.name,
                    c.name_span,
                    Var {
                        len: 1,
                        nodes: vec![id],
                        line,
                        is_result: false,
                    },
                )?;
                if let ConstValue::Bits(b) = c.value
                    && c.format.width() < 128
                    && b >> c.format.width() != 0
                {
                    return Err(cx.err(
                        ErrorKind::BadValue(format!(
                            "the pattern {b:#x} does not fit in {} ({} bits)",
                            c.format,
                            c.format.width()
                        )),
                        c.span,
                    ));
                }
                nodes.push(Node {
                    kind: NodeKind::Const { value: c.value },
                    var: c.name.clone(),
                    elem: None,
                    format: c.format,
                    latency: 0,
                    inputs: Vec::new(),
                    line,
                });
            }
            Item::Scale(_) | Item::Call(_) => {}
        }
    }
    let param_names: Vec<String> = params.iter().map(|(n, _)| n.clone()).collect();
    for item in &prog.items {
        let Item::Scale(s) = item else { continue };
        let Some(d) = decls.iter().find(|d| d.name == s.name) else {
            return Err(cx.err(
                ErrorKind::Undefined {
                    what: "variable".into(),
                    name: s.name.clone(),
                    expected: "a variable declared by /MEM or /REG before it is scaled".into(),
                },
                s.name_span,
            ));
        };
        if let Some((len, span)) = s.len
            && len != d.len
        {
            return Err(cx.err(
                ErrorKind::LengthMismatch {
                    var: s.name.clone(),
                    found: d.len,
                    expected: len,
                },
                span,
            ));
        }
        if scales.contains_key(&s.name) {
            return Err(cx.err(
                ErrorKind::BadDirective {
                    message: format!("`{}` is scaled twice", s.name),
                    expected: "one /SCALE per variable".into(),
                },
                s.name_span,
            ));
        }
        if s.offset.is_some() && d.role == Role::Result {
            return Err(cx.err(
                ErrorKind::BadDirective {
                    message: format!("result `{}` cannot have an offset", s.name),
                    expected: "`/SCALE name : scale;` for a result".into(),
                },
                s.span,
            ));
        }
        for e in std::iter::once(&s.scale).chain(s.offset.as_ref()) {
            let mut names = Vec::new();
            e.names(&mut names);
            if let Some(n) = names.iter().find(|n| !param_names.contains(n)) {
                return Err(cx.err(
                    ErrorKind::Undefined {
                        what: "name".into(),
                        name: n.clone(),
                        expected: "a #define macro or a /PARAM declared before it is used".into(),
                    },
                    s.span,
                ));
            }
            match e.eval(&params.iter().cloned().collect()) {
                Err(m) => return Err(cx.err(ErrorKind::BadValue(m), s.span)),
                Ok(v) if !v.is_finite() => {
                    return Err(cx.err(
                        ErrorKind::BadValue(format!(
                            "the scale of `{}` evaluates to {v} with the /PARAM defaults; expected a finite number",
                            s.name
                        )),
                        s.span,
                    ));
                }
                Ok(_) => {}
            }
        }
        scales.insert(s.name.clone(), (s.scale.clone(), s.offset.clone()));
    }
    for d in &decls {
        let (scale, offset) = scales.remove(&d.name).unwrap_or((Expr::Num(1.0), None));
        iface_vars.push(IfaceVar {
            role: d.role,
            name: d.name.clone(),
            host: d.host.clone(),
            len: d.len,
            format: d.format,
            unsigned: d.unsigned,
            scale,
            offset,
        });
    }

    // Pass 2: resolve the calls' arguments.
    let mut calls: Vec<Resolved> = Vec::new();
    for item in &prog.items {
        let Item::Call(call) = item else { continue };
        calls.push(resolve(&cx, call)?);
    }
    // Outputs define names; a result may be written (by its accumulator) exactly once.
    let mut writer: HashMap<String, usize> = HashMap::new();
    for (ci, rc) in calls.iter().enumerate() {
        let (name, pos) = &rc.output;
        let span = rc.call.args[*pos].1;
        let line = cx.line(span);
        match vars.get(name) {
            Some(v) if v.is_result => {
                if let Some(&other) = writer.get(name) {
                    return Err(cx.err(
                        ErrorKind::Redefined {
                            name: name.clone(),
                            first_line: cx.line(calls[other].call.span),
                        },
                        span,
                    ));
                }
            }
            Some(v) => {
                return Err(cx.err(
                    ErrorKind::Redefined {
                        name: name.clone(),
                        first_line: v.line,
                    },
                    span,
                ));
            }
            None => {
                vars.insert(
                    name.clone(),
                    Var {
                        len: 0,
                        nodes: Vec::new(),
                        line,
                        is_result: false,
                    },
                );
            }
        }
        writer.insert(name.clone(), ci);
    }
    // Every input must be defined; results cannot be read.
    for rc in &calls {
        for (name, _, pos) in &rc.inputs {
            let span = rc.call.args[*pos].1;
            match vars.get(name) {
                None => {
                    let known: Vec<&str> = vars.keys().map(String::as_str).collect();
                    let hint = suggest(name, known.into_iter())
                        .map(|s| format!(" (did you mean `{s}`?)"))
                        .unwrap_or_default();
                    return Err(cx.err(ErrorKind::Undefined { what: "variable".into(), name: name.clone(), expected: format!("a /MEM, /REG or /CONST declaration or the output of a primitive call{hint}") }, span));
                }
                Some(v) if v.is_result => {
                    return Err(cx.err(ErrorKind::BadArgument { primitive: rc.sig.name.into(), name: rc.sig.args[*pos].name.into(), message: format!("result `{name}` is only read by the host; expected a variable of the data flow") }, span));
                }
                Some(_) => {}
            }
        }
    }
    // Order the calls by their data dependencies; report a cycle.
    let order = order_calls(&cx, &calls, &writer)?;

    // Pass 3: build the nodes.
    for ci in order {
        let rc = &calls[ci];
        let mut n = 1u32;
        for (name, elem, _) in &rc.inputs {
            if elem.is_none() {
                n = n.max(vars[name].len);
            }
        }
        for (name, elem, pos) in &rc.inputs {
            let v = &vars[name];
            let span = rc.call.args[*pos].1;
            match elem {
                Some(e) if *e >= v.len => {
                    return Err(cx.err(
                        ErrorKind::BadArgument {
                            primitive: rc.sig.name.into(),
                            name: rc.sig.args[*pos].name.into(),
                            message: format!(
                                "index {e} is out of range for `{name}`, which has {} element(s)",
                                v.len
                            ),
                        },
                        span,
                    ));
                }
                None if v.len != n && v.len != 1 => {
                    return Err(cx.err(
                        ErrorKind::LengthMismatch {
                            var: name.clone(),
                            found: v.len,
                            expected: n,
                        },
                        span,
                    ));
                }
                _ => {}
            }
        }
        let (out, out_pos) = &rc.output;
        let out_span = rc.call.args[*out_pos].1;
        let line = cx.line(rc.call.name_span);
        let mut ids = Vec::new();
        let mut first_op: Option<PrimOp> = None;
        for e in 0..n {
            let mut inputs = Vec::new();
            let mut formats = Vec::new();
            for (name, elem, _) in &rc.inputs {
                let v = &vars[name];
                let k = match elem {
                    Some(k) => *k,
                    None if v.len == 1 => 0,
                    None => e,
                };
                let id = v.nodes[k as usize];
                inputs.push(id);
                formats.push(nodes[id].format);
            }
            let args = CallArgs {
                selector: rc.selector.clone(),
                ints: rc.ints.clone(),
                inputs: formats.clone(),
            };
            let op = PrimOp::build(rc.sig, &args).map_err(|be| match be {
                BuildError::Arg { index, message } => {
                    let span = rc.call.args.get(index).map_or(rc.call.name_span, |a| a.1);
                    let argname = rc.sig.args.get(index).map_or("?", |a| a.name);
                    cx.err(
                        ErrorKind::BadArgument {
                            primitive: rc.sig.name.into(),
                            name: argname.into(),
                            message,
                        },
                        span,
                    )
                }
                BuildError::Input { input, expected } => {
                    let (name, elem, pos) = &rc.inputs[input];
                    let shown = match (elem, vars[name].len) {
                        (Some(k), _) => format!("{name}[{k}]"),
                        (None, l) if l > 1 => format!("{name}[{e}]"),
                        _ => name.clone(),
                    };
                    cx.err(
                        ErrorKind::FormatMismatch {
                            var: shown,
                            found: formats[input].to_string(),
                            consumer: format!(
                                "`{}` (argument `{}`)",
                                rc.sig.name, rc.sig.args[*pos].name
                            ),
                            expected,
                        },
                        rc.call.args[*pos].1,
                    )
                }
            })?;
            first_op.get_or_insert(op);
            ids.push(nodes.len());
            nodes.push(Node {
                kind: NodeKind::Op(op),
                var: out.clone(),
                elem: (n > 1).then_some(e),
                format: op.output_format(),
                latency: op.stages(),
                inputs,
                line,
            });
        }
        let is_acc = first_op.is_some_and(|o| o.is_accumulator());
        let v = vars.get(out).cloned();
        match (v, is_acc) {
            (Some(v), true) if v.is_result => {
                let Some(d) = decls.iter().find(|d| d.name == *out) else {
                    continue;
                };
                if d.len != n {
                    return Err(cx.err(
                        ErrorKind::LengthMismatch {
                            var: out.clone(),
                            found: d.len,
                            expected: n,
                        },
                        out_span,
                    ));
                }
                let f = first_op.map(|o| o.output_format()).unwrap_or(d.format);
                if f != d.format {
                    return Err(cx.err(
                        ErrorKind::FormatMismatch {
                            var: out.clone(),
                            found: f.to_string(),
                            consumer: format!("the declaration of result `{out}`"),
                            expected: d.format.to_string(),
                        },
                        out_span,
                    ));
                }
            }
            (_, true) => {
                return Err(cx.err(ErrorKind::BadArgument { primitive: rc.sig.name.into(), name: rc.sig.args[*out_pos].name.into(), message: format!("an accumulator writes a result, and `{out}` is not one; expected a declaration `/REG {out} => host : format;`") }, out_span));
            }
            (Some(v), false) if v.is_result => {
                return Err(cx.err(ErrorKind::BadArgument { primitive: rc.sig.name.into(), name: rc.sig.args[*out_pos].name.into(), message: format!("result `{out}` must be written by an accumulator (pg_fix_accum, pg_float_accum, pg_float_fixaccum)") }, out_span));
            }
            _ => {}
        }
        if let Some(v) = vars.get_mut(out) {
            v.len = n;
            v.nodes = ids;
        }
    }
    for d in &decls {
        if d.role == Role::Result && !writer.contains_key(&d.name) {
            return Err(cx.err(
                ErrorKind::ResultNeverWritten {
                    name: d.name.clone(),
                },
                d.name_span,
            ));
        }
    }
    let interface = Interface {
        name: name.to_string(),
        npipe: npipe.unwrap_or(1),
        nvmp: nvmp.unwrap_or(1),
        params,
        vars: iface_vars,
    };
    Ok(Pipeline { nodes, interface })
}

fn resolve<'a>(cx: &Ctx<'_>, call: &'a Call) -> Result<Resolved<'a>, Error> {
    let Some(sig) = catalog::signature(&call.name) else {
        let suggestion = suggest(&call.name, catalog::SIGNATURES.iter().map(|s| s.name));
        return Err(cx.err(
            ErrorKind::UnknownPrimitive {
                name: call.name.clone(),
                suggestion,
            },
            call.name_span,
        ));
    };
    let (lo, hi) = sig.arity();
    if call.args.len() < lo || call.args.len() > hi {
        let expected = if lo == hi {
            lo.to_string()
        } else {
            format!("{lo} to {hi}")
        };
        return Err(cx.err(
            ErrorKind::ArgCount {
                primitive: sig.name.into(),
                expected,
                found: call.args.len(),
                signature: sig.arg_list(),
            },
            call.name_span,
        ));
    }
    let mut r = Resolved {
        call,
        sig,
        selector: None,
        ints: Vec::new(),
        inputs: Vec::new(),
        output: (String::new(), 0),
    };
    for (pos, spec) in sig.args.iter().enumerate() {
        let bad = |message: String, span: Span| {
            cx.err(
                ErrorKind::BadArgument {
                    primitive: sig.name.into(),
                    name: spec.name.into(),
                    message,
                },
                span,
            )
        };
        let Some((e, span)) = call.args.get(pos) else {
            r.ints.push((None, pos));
            continue;
        };
        match spec.kind {
            ArgKind::Selector(opts) => match e {
                Expr::Name(n) if opts.contains(&n.as_str()) => r.selector = Some(n.clone()),
                _ => return Err(bad(format!("expected one of {}", opts.join(", ")), *span)),
            },
            ArgKind::Input => match e {
                Expr::Name(n) => r.inputs.push((n.clone(), None, pos)),
                Expr::Index(n, idx) => {
                    let k = const_int(idx, "an element index", 0, 1023)
                        .map_err(|k| cx.err(k, *span))?;
                    r.inputs.push((n.clone(), Some(k as u32), pos));
                }
                _ => {
                    return Err(bad(
                        "expected an input variable, such as `dx` or `x2[0]`".into(),
                        *span,
                    ));
                }
            },
            ArgKind::Output => match e {
                Expr::Name(n) => r.output = (n.clone(), pos),
                _ => return Err(bad(
                    "expected the name of the output variable (a whole variable, not an element)"
                        .into(),
                    *span,
                )),
            },
            ArgKind::Int => {
                let v = const_int(e, &format!("`{}`", spec.name), -(1 << 40), 1 << 40).map_err(
                    |k| match k {
                        ErrorKind::BadValue(m) => bad(m, *span),
                        k => cx.err(k, *span),
                    },
                )?;
                r.ints.push((Some(v), pos));
            }
        }
    }
    Ok(r)
}

fn order_calls(
    cx: &Ctx<'_>,
    calls: &[Resolved],
    writer: &HashMap<String, usize>,
) -> Result<Vec<usize>, Error> {
    // 0 = new, 1 = on the stack, 2 = done
    let mut state = vec![0u8; calls.len()];
    let mut order = Vec::with_capacity(calls.len());
    let deps = |ci: usize| -> Vec<usize> {
        calls[ci]
            .inputs
            .iter()
            .filter_map(|(n, _, _)| writer.get(n).copied())
            .collect()
    };
    for root in 0..calls.len() {
        if state[root] != 0 {
            continue;
        }
        let mut stack: Vec<(usize, Vec<usize>)> = vec![(root, deps(root))];
        state[root] = 1;
        while let Some((ci, pending)) = stack.last_mut() {
            let ci = *ci;
            if let Some(d) = pending.pop() {
                match state[d] {
                    0 => {
                        state[d] = 1;
                        let dd = deps(d);
                        stack.push((d, dd));
                    }
                    1 => {
                        // The cycle: from d up the stack to ci, then back to d.
                        let from = stack.iter().position(|(c, _)| *c == d).unwrap_or(0);
                        let mut path: Vec<String> = stack[from..]
                            .iter()
                            .map(|(c, _)| calls[*c].output.0.clone())
                            .collect();
                        path.reverse();
                        path.insert(0, calls[d].output.0.clone());
                        path.dedup();
                        if path.first() != path.last() || path.len() == 1 {
                            path.push(calls[d].output.0.clone());
                        }
                        return Err(cx.err(ErrorKind::Cycle { path }, calls[ci].call.name_span));
                    }
                    _ => {}
                }
            } else {
                state[ci] = 2;
                order.push(ci);
                stack.pop();
            }
        }
    }
    Ok(order)
}
