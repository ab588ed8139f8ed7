//! Code generation: a basis spec and θ as self-contained real-time code, C99 or `no_std`
//! Rust, that evaluates one sample of the feedforward f = Ψ(r)θ (II.9) from the reference's
//! derivatives at that sample.
//!
//! The generated code walks the same parsed term tree as the evaluator ([`crate::terms`]), so
//! it has its semantics exactly: every subexpression over numbers and constants is computed
//! here, by the evaluator, and written as a literal; `sign(0) = 0`; `x^k` for an integral
//! exponent `|k| <= 64` is the binary powering of `f64::powi`, any other exponent `pow`;
//! `abs`, `sin`, `cos`, `tanh`, `exp`, `sqrt` are the C math library's; a definition is
//! computed once per sample, in order, and only when a column needs it. The spec's time shift
//! is a preview the caller applies: `r[c][d]` is derivative `d` (pos, vel, acc, jerk, snap) of
//! channel `c` at the sample's time plus `shift` samples.
//!
//! A rational basis (f = A(θ_a)⁻¹Ψθ_b, [`crate::rowfilter`]) adds, per input row, the
//! denominator `a(q) = Σ_l α_l q^l` (lags `−LAG … LAG`, α linear in θ_a) as a causal
//! direct-form IIR filter with caller-owned state. Its inverse is causal and stable when the
//! highest lag `L` with `α_L ≠ 0` is `>= 0` and every root of `q^LAG a(q)` lies inside the
//! unit circle (a Schur–Cohn test); then `y[t] = (g[t] − Σ_i α_{L−i} y[t−i]) / α_L` and the
//! output is `y[t − L]`, the recursion `milc` applies forwards in time. Otherwise export is an
//! error naming the row and why; the generated reset runs the same test on a new θ.
//!
//! Every check runs before any text is produced: a spec the target cannot express is an error,
//! and nothing is written.

use std::collections::HashMap;
use std::fmt::Write as _;

use crate::error::{CoreError, Result};
use crate::terms::{integer_exponent, signal_exponent, BasisSpec, Node, Op, Scope, Term};
use crate::terms::{FUNCTIONS, ORDERS};

/// The lags of a denominator's coefficients: `−LAG … LAG`.
pub const LAG: usize = 2;
/// Coefficients of one row's denominator, lags `−LAG … LAG`.
pub const NLAG: usize = 2 * LAG + 1;

/// A target language.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Lang {
    /// C99: `PREFIX.h` and `PREFIX.c`, only `<math.h>`.
    C,
    /// Rust: `PREFIX.rs`, a `no_std` module.
    Rust,
}

impl Lang {
    /// The names [`Lang::parse`] accepts.
    pub const NAMES: [&'static str; 2] = ["c", "rust"];

    /// `"c"` or `"rust"`; the error lists the names.
    pub fn parse(name: &str) -> Result<Lang> {
        match name {
            "c" => Ok(Lang::C),
            "rust" => Ok(Lang::Rust),
            _ => Err(CoreError::invalid(
                "lang",
                format!("expected one of {:?}, got {name:?}", Lang::NAMES),
            )),
        }
    }
}

/// The denominator of a rational basis, per input row: α(θ_a) = `base` + Σ_k θ_a,k
/// `columns[k]`, coefficients of `f[t + l]` for the lags `l = −LAG … LAG`.
#[derive(Debug, Clone, PartialEq)]
pub struct Denominator {
    /// θ_a's names (they follow the basis columns in θ).
    pub names: Vec<String>,
    /// What each θ_a multiplies, for the header (e.g. `x: vel`).
    pub described: Vec<String>,
    /// Per row: the constant part of α (1 at lag 0, plus any fixed terms).
    pub base: Vec<[f64; NLAG]>,
    /// Per θ_a, per row: its coefficients.
    pub columns: Vec<Vec<[f64; NLAG]>>,
}

/// What to export.
#[derive(Debug, Clone, Copy)]
pub struct Export<'a> {
    /// The basis (its columns are θ's first names, in order).
    pub basis: &'a BasisSpec,
    /// The reference's channel names, in the order of `r[c]`.
    pub channels: &'a [String],
    /// Named numbers the terms use.
    pub constants: &'a [(String, f64)],
    /// The preview in samples: `r` is the reference at `t + shift·Ts`.
    pub shift: f64,
    /// θ's default values (the columns', then the denominator's).
    pub theta: &'a [f64],
    /// θ's units, one per value (`""` where unknown).
    pub units: &'a [String],
    /// The spec's hash, which a θ file carries.
    pub spec_hash: &'a str,
    /// The denominator of a rational basis.
    pub denominator: Option<&'a Denominator>,
}

/// A generated file: its name and its text.
#[derive(Debug, Clone, PartialEq)]
pub struct File {
    /// File name (no directory).
    pub name: String,
    /// Contents.
    pub text: String,
}

/// An expression of the generated code: the term tree with names resolved and every
/// subexpression over numbers and constants evaluated.
#[derive(Debug, Clone, PartialEq)]
enum Expr {
    Num(f64),
    /// Derivative `d` of channel `c`: `r[c][d]`.
    Deriv(usize, usize),
    /// A definition computed earlier in the sample (index into [`Program::defs`]).
    Def(usize),
    Neg(Box<Expr>),
    Bin(Op, Box<Expr>, Box<Expr>),
    Call(usize, Box<Expr>),
    Powi(Box<Expr>, i32),
    Powf(Box<Expr>, f64),
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Name {
    Deriv(usize, usize),
    Scalar,
    Signal(usize),
    /// A definition no column needs (never emitted).
    Unused,
}

/// What the code computes per sample.
struct Program {
    /// θ's names: the columns', then the denominator's.
    names: Vec<String>,
    /// Signal definitions in order: name and expression.
    defs: Vec<(String, Expr)>,
    /// Per row: (θ index, term).
    rows: Vec<Vec<(usize, Expr)>>,
    /// Whether the basis is rational (its denominator checked causal and stable at θ).
    rational: bool,
}

struct Lowering<'a> {
    names: HashMap<String, Name>,
    scope: Scope<'a>,
}

impl Lowering<'_> {
    fn is_scalar(&self, node: &Node) -> bool {
        match node {
            Node::Num(_) => true,
            Node::Var(name) => self.names.get(name) == Some(&Name::Scalar),
            Node::Neg(a) | Node::Call(_, a) => self.is_scalar(a),
            Node::Chain(a, rest) => {
                self.is_scalar(a) && rest.iter().all(|(_, b)| self.is_scalar(b))
            }
            Node::Pow(a, b) => self.is_scalar(a) && self.is_scalar(b),
        }
    }

    /// `node` of `term` as an expression; the names are known (checked by the caller).
    fn lower(&self, term: &Term, node: &Node) -> Result<Expr> {
        if self.is_scalar(node) {
            return Ok(Expr::Num(term.subterm(node).evaluate_scalar(&self.scope)?));
        }
        Ok(match node {
            Node::Num(_) => unreachable!("a number is scalar"),
            Node::Var(name) => match self.names[name] {
                Name::Deriv(c, d) => Expr::Deriv(c, d),
                Name::Signal(i) => Expr::Def(i),
                Name::Scalar | Name::Unused => unreachable!("a signal definition in use"),
            },
            Node::Neg(a) => Expr::Neg(Box::new(self.lower(term, a)?)),
            Node::Call(f, a) => Expr::Call(*f, Box::new(self.lower(term, a)?)),
            Node::Pow(a, b) => {
                if !self.is_scalar(b) {
                    return Err(signal_exponent(term.text()));
                }
                let e = term.subterm(b).evaluate_scalar(&self.scope)?;
                let base = Box::new(self.lower(term, a)?);
                match integer_exponent(e) {
                    Some(k) => Expr::Powi(base, k),
                    None => Expr::Powf(base, e),
                }
            }
            // a flat sum or product, left to right as the evaluator computes it
            Node::Chain(a, rest) => {
                let mut acc = self.lower(term, a)?;
                for (op, b) in rest {
                    acc = Expr::Bin(*op, Box::new(acc), Box::new(self.lower(term, b)?));
                }
                acc
            }
        })
    }
}

/// Names no prefix may take: the keywords of Rust (the prefix names a Rust module) and C.
const RESERVED: [&str; 58] = [
    "as", "async", "await", "break", "const", "continue", "crate", "dyn", "else", "enum", "extern",
    "false", "fn", "for", "if", "impl", "in", "let", "loop", "match", "mod", "move", "mut", "pub",
    "ref", "return", "self", "static", "struct", "super", "trait", "true", "type", "unsafe", "use",
    "where", "while", "abstract", "become", "box", "do", "final", "macro", "override", "priv",
    "typeof", "unsized", "virtual", "yield", "try", "auto", "char", "double", "float", "int",
    "long", "short", "void",
];

fn check_prefix(prefix: &str) -> Result<()> {
    let mut cs = prefix.chars();
    let ok = cs.next().is_some_and(|c| c.is_ascii_alphabetic())
        && cs.all(|c| c.is_ascii_alphanumeric() || c == '_')
        && prefix.len() <= 64;
    if !ok {
        return Err(CoreError::invalid(
            "prefix",
            format!(
                "expected an identifier of at most 64 ASCII letters, digits and '_', starting \
                 with a letter, got {prefix:?}"
            ),
        ));
    }
    if RESERVED.contains(&prefix) {
        return Err(CoreError::invalid(
            "prefix",
            format!("{prefix:?} is a keyword of C or Rust"),
        ));
    }
    Ok(())
}

/// The highest lag with a non-zero coefficient and the polynomial degree of `q^LAG a(q)`,
/// when the inverse of `a` is causal and stable; `Err(true)` when it would need an advance,
/// `Err(false)` when a root is on or outside the unit circle.
fn causal_inverse(alpha: &[f64; NLAG]) -> std::result::Result<(usize, usize), bool> {
    let lead = (LAG..NLAG).rev().find(|&i| alpha[i] != 0.0).ok_or(true)?;
    let deg = lead;
    // p[0] z^deg + … + p[deg]: p[j] = α at lag (lead − LAG) − j
    let mut p = [0.0; NLAG];
    for (j, v) in p.iter_mut().enumerate().take(deg + 1) {
        *v = alpha[lead - j];
    }
    // Schur–Cohn: every root inside iff every reflection coefficient is inside (−1, 1)
    for k in (1..=deg).rev() {
        let rc = p[k] / p[0];
        if rc.is_nan() || rc.abs() >= 1.0 {
            return Err(false);
        }
        let q: Vec<f64> = (0..k).map(|i| p[i] - rc * p[k - i]).collect();
        p[..k].copy_from_slice(&q);
    }
    Ok((lead - LAG, deg))
}

/// α per row at θ_a, summed as the generated reset sums it (the θ_a terms, then the base).
fn coefficients(den: &Denominator, theta_a: &[f64]) -> Vec<[f64; NLAG]> {
    (0..den.base.len())
        .map(|row| {
            let mut a = [0.0; NLAG];
            for (l, v) in a.iter_mut().enumerate() {
                let mut s: Option<f64> = None;
                for (k, col) in den.columns.iter().enumerate() {
                    if col[row][l] != 0.0 {
                        let t = theta_a[k] * col[row][l];
                        s = Some(s.map_or(t, |s| s + t));
                    }
                }
                *v = s.map_or(den.base[row][l], |s| s + den.base[row][l]);
            }
            a
        })
        .collect()
}

fn check_denominator(e: &Export<'_>, den: &Denominator, nb: usize) -> Result<()> {
    let nu = e.basis.rows.len();
    if den.base.len() != nu {
        return Err(CoreError::shape(
            "denominator base",
            format!("one row of {NLAG} coefficients per input ({nu})"),
            format!("{} rows", den.base.len()),
        ));
    }
    let na = den.names.len();
    if den.columns.len() != na || den.described.len() != na {
        return Err(CoreError::shape(
            "denominator columns",
            format!("one per θ_a name ({na})"),
            format!(
                "{} columns, {} descriptions",
                den.columns.len(),
                den.described.len()
            ),
        ));
    }
    for (k, col) in den.columns.iter().enumerate() {
        if col.len() != nu {
            return Err(CoreError::shape(
                &format!("denominator column {:?}", den.names[k]),
                format!("one row per input ({nu})"),
                format!("{} rows", col.len()),
            ));
        }
    }
    let all = den.base.iter().chain(den.columns.iter().flatten());
    let flat: Vec<f64> = all.flatten().copied().collect();
    crate::error::check_finite_vector("denominator coefficients", &flat, None)?;
    for (row, a) in coefficients(den, &e.theta[nb..]).iter().enumerate() {
        let name = &e.basis.rows[row];
        match causal_inverse(a) {
            Ok(_) => {}
            Err(true) => {
                return Err(CoreError::invalid(
                    "denominator",
                    format!(
                        "row {name:?}: at this θ, A(θ_a) has no term in f[t], f[t+1] or f[t+2]: \
                         its inverse needs an advance, which a controller cannot run"
                    ),
                ))
            }
            Err(false) => {
                return Err(CoreError::invalid(
                    "denominator",
                    format!(
                        "row {name:?}: at this θ, A(θ_a) has a root on or outside the unit \
                         circle, so its stable inverse is non-causal (milc runs that part \
                         backwards over the whole trial), which a controller cannot run sample \
                         by sample; export a θ whose denominator is stable \
                         (RationalBasisILC(unstable=\"reflect\") keeps it so)"
                    ),
                ))
            }
        }
    }
    Ok(())
}

fn program(e: &Export<'_>) -> Result<Program> {
    let spec = e.basis;
    let nu = spec.rows.len();
    let nb = spec.columns.len();
    let na = e.denominator.map_or(0, |d| d.names.len());
    let names: Vec<String> = spec
        .columns
        .iter()
        .map(|(n, _)| n.clone())
        .chain(e.denominator.iter().flat_map(|d| d.names.iter().cloned()))
        .collect();
    for (name, values) in [("theta", e.theta.len()), ("units", e.units.len())] {
        if values != nb + na {
            return Err(CoreError::shape(
                name,
                format!(
                    "({},) (one per θ name: {nb} columns, {na} denominator)",
                    nb + na
                ),
                format!("({values},)"),
            ));
        }
    }
    crate::error::check_finite_vector("theta", e.theta, Some(&names))?;
    if !e.shift.is_finite() {
        return Err(CoreError::NonFinite {
            what: "shift".into(),
            at: crate::error::At::Value,
            value: e.shift,
        });
    }
    spec.check_columns()?;
    let mut scope = Scope::from_derivatives(&[], 0, e.channels)?;
    let mut table = HashMap::new();
    for (c, ch) in e.channels.iter().enumerate() {
        for (d, order) in ORDERS.iter().enumerate() {
            table.insert(format!("{order}_{ch}"), Name::Deriv(c, d));
        }
    }
    for (name, v) in e.constants {
        scope.add_constant(name, *v)?;
        table.insert(name.clone(), Name::Scalar);
    }
    let needed = spec.needed();
    let mut low = Lowering {
        names: table,
        scope,
    };
    let mut defs = Vec::new();
    for (name, term) in &spec.definitions {
        low.scope.check(term)?;
        if needed.contains(name) && low.is_scalar(term.root()) {
            low.scope.define(name, term)?;
            low.names.insert(name.clone(), Name::Scalar);
            continue;
        }
        let kind = if needed.contains(name) {
            defs.push((name.clone(), low.lower(term, term.root())?));
            Name::Signal(defs.len() - 1)
        } else {
            Name::Unused
        };
        low.scope.add_signal(name, Vec::new())?;
        low.names.insert(name.clone(), kind);
    }
    let mut rows = vec![Vec::new(); nu];
    for (k, (_, terms)) in spec.columns.iter().enumerate() {
        for (r, term) in terms.iter().enumerate() {
            if let Some(term) = term {
                low.scope.check(term)?;
                rows[r].push((k, low.lower(term, term.root())?));
            }
        }
    }
    if let Some(d) = e.denominator {
        check_denominator(e, d, nb)?;
    }
    Ok(Program {
        names,
        defs,
        rows,
        rational: e.denominator.is_some(),
    })
}

/// What the expressions use, so that only those helpers are emitted.
#[derive(Default)]
struct Uses {
    functions: Vec<usize>,
    powi: bool,
    powf: bool,
    reference: bool,
}

impl Uses {
    fn of(p: &Program) -> Uses {
        fn walk(e: &Expr, u: &mut Uses) {
            match e {
                Expr::Num(_) | Expr::Def(_) => {}
                Expr::Deriv(..) => u.reference = true,
                Expr::Neg(a) => walk(a, u),
                Expr::Bin(_, a, b) => {
                    walk(a, u);
                    walk(b, u);
                }
                Expr::Call(f, a) => {
                    if !u.functions.contains(f) {
                        u.functions.push(*f);
                    }
                    walk(a, u);
                }
                Expr::Powi(a, _) => {
                    u.powi = true;
                    walk(a, u);
                }
                Expr::Powf(a, _) => {
                    u.powf = true;
                    walk(a, u);
                }
            }
        }
        let mut u = Uses::default();
        let all = p.defs.iter().map(|(_, e)| e);
        for e in all.chain(p.rows.iter().flatten().map(|(_, e)| e)) {
            walk(e, &mut u);
        }
        u.functions.sort_unstable();
        u
    }

    /// The math-library functions called (beyond the helpers), by name.
    fn libm(&self) -> Result<Vec<&'static str>> {
        let mut out = Vec::new();
        for &f in &self.functions {
            match FUNCTIONS[f] {
                "sign" | "abs" => {}
                name @ ("sin" | "cos" | "tanh" | "exp" | "sqrt") => out.push(name),
                other => {
                    return Err(CoreError::invalid(
                        "export",
                        format!("the function {other:?} has no translation in generated code"),
                    ))
                }
            }
        }
        if self.powf {
            out.push("pow");
        }
        Ok(out)
    }
}

/// A number as a literal of both languages (negative numbers parenthesised).
fn num(v: f64) -> String {
    if v.is_sign_negative() {
        format!("({v:?})")
    } else {
        format!("{v:?}")
    }
}

/// A C string literal: `\`, `"` and `?` (trigraphs) escaped, anything but printable ASCII as
/// octal escapes of its UTF-8 bytes.
fn c_string(s: &str) -> String {
    let mut out = String::from("\"");
    for b in s.bytes() {
        match b {
            b'\\' | b'"' | b'?' => {
                out.push('\\');
                out.push(b as char);
            }
            0x20..=0x7e => out.push(b as char),
            _ => write!(out, "\\{b:03o}").expect("a String"),
        }
    }
    out.push('"');
    out
}

/// Items as Rust literals, comma-separated.
fn debug_list<T: std::fmt::Debug>(items: &[T]) -> String {
    let v: Vec<String> = items.iter().map(|v| format!("{v:?}")).collect();
    v.join(", ")
}

/// Text safe inside a C block comment and a Rust line comment.
fn comment(s: &str) -> String {
    s.chars()
        .map(|c| if c.is_control() { ' ' } else { c })
        .collect::<String>()
        .replace("*/", "*\\/")
}

struct Writer<'a> {
    e: &'a Export<'a>,
    p: &'a Program,
    lang: Lang,
    prefix: &'a str,
}

impl Writer<'_> {
    fn ident(&self, helper: &str) -> String {
        match self.lang {
            Lang::C => format!("{}_{helper}", self.prefix),
            Lang::Rust => helper.to_string(),
        }
    }

    fn def_name(&self, i: usize) -> String {
        format!("d_{}", self.p.defs[i].0)
    }

    /// `e` as code; `bare` omits the parentheses around an operator at the top.
    fn expr(&self, e: &Expr, bare: bool) -> String {
        let wrap = |s: String| if bare { s } else { format!("({s})") };
        match e {
            Expr::Num(v) => num(*v),
            Expr::Deriv(c, d) => format!("r[{c}][{d}]"),
            Expr::Def(i) => self.def_name(*i),
            Expr::Neg(a) => wrap(format!("-{}", self.expr(a, false))),
            Expr::Bin(op, a, b) => {
                let sym = match op {
                    Op::Add => "+",
                    Op::Sub => "-",
                    Op::Mul => "*",
                    Op::Div => "/",
                };
                wrap(format!(
                    "{} {sym} {}",
                    self.expr(a, false),
                    self.expr(b, false)
                ))
            }
            Expr::Call(f, a) => {
                let arg = self.expr(a, true);
                match (FUNCTIONS[*f], self.lang) {
                    ("sign", _) => format!("{}({arg})", self.ident("sign")),
                    ("abs", _) => format!("fabs({arg})"),
                    (name, Lang::C) => format!("{name}({arg})"),
                    (name, Lang::Rust) => format!("m::{name}({arg})"),
                }
            }
            Expr::Powi(a, k) => format!("{}({}, {k})", self.ident("powi"), self.expr(a, true)),
            Expr::Powf(a, x) => {
                let base = self.expr(a, true);
                match self.lang {
                    Lang::C => format!("pow({base}, {})", num(*x)),
                    Lang::Rust => format!("m::pow({base}, {})", num(*x)),
                }
            }
        }
    }

    /// The sum Σ θ_k term_k of each row, as statements assigning `target[row]`.
    fn rows(&self, target: &str, indent: &str) -> String {
        let mut out = String::new();
        if self.p.rows.iter().all(Vec::is_empty) {
            let unused = if self.lang == Lang::C {
                "(void)theta;"
            } else {
                "let _ = theta;"
            };
            writeln!(out, "{indent}{unused}").expect("a String");
        }
        for (r, terms) in self.p.rows.iter().enumerate() {
            let row = comment(&self.e.basis.rows[r]);
            match self.lang {
                Lang::C => writeln!(out, "{indent}/* {row} */"),
                Lang::Rust => writeln!(out, "{indent}// {row}"),
            }
            .expect("a String");
            let sum = if terms.is_empty() {
                "0.0".to_string()
            } else {
                let parts: Vec<String> = terms
                    .iter()
                    .map(|(k, e)| format!("theta[{k}] * {}", self.expr(e, false)))
                    .collect();
                parts.join(&format!("\n{indent}    + "))
            };
            writeln!(out, "{indent}{target}[{r}] = {sum};").expect("a String");
        }
        out
    }

    fn definitions(&self, indent: &str) -> String {
        let mut out = String::new();
        let decl = if self.lang == Lang::C {
            "const double"
        } else {
            "let"
        };
        for (i, (_, e)) in self.p.defs.iter().enumerate() {
            let name = self.def_name(i);
            writeln!(out, "{indent}{decl} {name} = {};", self.expr(e, true)).expect("a String");
        }
        out
    }

    /// The header comment's lines.
    fn about(&self) -> Vec<String> {
        let e = self.e;
        let spec = e.basis;
        let (nch, nu, nth) = (e.channels.len(), spec.rows.len(), e.theta.len());
        let (hash_fn, shift_name) = match self.lang {
            Lang::C => (
                format!("{}_spec_hash_matches", self.prefix),
                self.macro_("SHIFT"),
            ),
            Lang::Rust => ("spec_hash_matches".to_string(), "SHIFT".to_string()),
        };
        let list = |v: &[String]| {
            let items: Vec<String> = v
                .iter()
                .enumerate()
                .map(|(i, s)| format!("{i} {s}"))
                .collect();
            items.join(", ")
        };
        let kind = if e.denominator.is_some() {
            "f = A(θ_a)⁻¹Ψ(r)θ_b (a rational basis)"
        } else {
            "f = Ψ(r)θ (II.9)"
        };
        let mut out = vec![
            format!(
                "{}: the learnt feedforward {kind}, one sample per call.",
                self.prefix
            ),
            format!(
                "Generated by milc {}; do not edit: export again (milc export).",
                env!("CARGO_PKG_VERSION")
            ),
            String::new(),
            format!(
                "spec hash {}: a θ file's \"spec_hash\" must equal it ({hash_fn}).",
                e.spec_hash
            ),
            format!("inputs f[u] ({nu}): {}", list(&spec.rows)),
            format!("reference r[c][d] ({nch} channels): {}", list(e.channels)),
            format!(
                "  derivative d: {}",
                ORDERS
                    .iter()
                    .enumerate()
                    .map(|(d, o)| format!("{d} {o}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
            format!(
                "preview: r is the reference at t + {shift_name}·Ts, {shift_name} = {:?} samples \
                 (evaluate the setpoint generator there).",
                e.shift
            ),
        ];
        if !e.constants.is_empty() {
            let c: Vec<String> = e
                .constants
                .iter()
                .map(|(k, v)| format!("{k} = {v:?}"))
                .collect();
            out.push(format!("constants: {}", c.join(", ")));
        }
        if !spec.definitions.is_empty() {
            out.push("definitions (in order):".into());
            for (k, t) in &spec.definitions {
                out.push(format!("  {k} = {}", t.text()));
            }
        }
        out.push(format!(
            "theta ({nth}, in this order: name [unit] = exported value: row: term):"
        ));
        let names = &self.p.names;
        for (k, (name, terms)) in spec.columns.iter().enumerate() {
            let unit = &e.units[k];
            let unit = if unit.is_empty() {
                String::new()
            } else {
                format!(" [{unit}]")
            };
            let per_row: Vec<String> = terms
                .iter()
                .zip(&spec.rows)
                .filter_map(|(t, r)| t.as_ref().map(|t| format!("{r}: {}", t.text())))
                .collect();
            out.push(format!(
                "  [{k}] {name}{unit} = {:?}: {}",
                e.theta[k],
                per_row.join("; ")
            ));
        }
        if let Some(d) = e.denominator {
            out.push(
                "denominator A(θ_a) = 1 + Σ θ_a,k ξ_k per row (ξ central differences), applied \
                 as a causal filter:"
                    .into(),
            );
            let nb = spec.columns.len();
            for (k, what) in d.described.iter().enumerate() {
                let unit = &e.units[nb + k];
                let unit = if unit.is_empty() {
                    String::new()
                } else {
                    format!(" [{unit}]")
                };
                out.push(format!(
                    "  [{}] {}{unit} = {:?}: {what}",
                    nb + k,
                    names[nb + k],
                    e.theta[nb + k]
                ));
            }
        }
        out.iter().map(|s| comment(s)).collect()
    }

    fn macro_(&self, name: &str) -> String {
        format!("{}_{name}", self.prefix.to_ascii_uppercase())
    }

    // ---- C ------------------------------------------------------------------------------
    fn c_files(&self) -> Result<Vec<File>> {
        let u = Uses::of(self.p);
        u.libm()?;
        let p = self.prefix;
        let e = self.e;
        let rational = self.p.rational;
        let m = |s: &str| self.macro_(s);
        let (nch, nder, nu, nth) = (m("NCH"), m("NDER"), m("NU"), m("NTHETA"));
        let mut h = String::from("/*\n");
        for line in self.about() {
            let line = format!(" * {line}");
            writeln!(h, "{}", line.trim_end()).expect("a String");
        }
        h.push_str(" */\n");
        let guard = m("H");
        let state_arg = if rational {
            format!(" {p}_state *state,")
        } else {
            String::new()
        };
        write!(
            h,
            "#ifndef {guard}
#define {guard}

#ifdef __cplusplus
extern \"C\" {{
#endif

#define {nch} {}
#define {nder} {}
#define {nu} {}
#define {nth} {}
/* r is the reference at t + {shift}·Ts (samples) */
#define {shift} {}
#define {hash} {}

/* θ in name order: the exported values, the names, the units (\"\" where unknown) */
extern const double {p}_theta_default[{nth}];
extern const char *const {p}_theta_names[{nth}];
extern const char *const {p}_theta_units[{nth}];
/* the reference channels (r[c]) and the inputs (f[u]) */
extern const char *const {p}_channels[{nch}];
extern const char *const {p}_rows[{nu}];

/* 1 when hash (a θ file's \"spec_hash\") is {hash}, else 0 */
int {p}_spec_hash_matches(const char *hash);
",
            e.channels.len(),
            ORDERS.len(),
            e.basis.rows.len(),
            e.theta.len(),
            num(e.shift),
            c_string(e.spec_hash),
            shift = m("SHIFT"),
            hash = m("SPEC_HASH"),
        )
        .expect("a String");
        if rational {
            write!(
                h,
                "
/* The state of A(θ_a)⁻¹, one per feedforward stream, owned by the caller. Set it with
 * {p}_reset before the first sample of a move (and whenever θ changes). */
typedef struct {{
    double c[{nu}][5]; /* per row: 1/α_L, then α_(L-i)/α_L */
    double y[{nu}][4]; /* per row: the filter's last outputs, newest first */
    int lead[{nu}];    /* per row: L, the delay in samples */
    int deg[{nu}];     /* per row: the filter's order */
    int ok;
}} {p}_state;

/* Zero the state and set the filter from theta's θ_a: 0 when A(θ_a)⁻¹ is causal and stable
 * on every row, else 1 + the first row where it is not ({p}_feedforward then gives 0). */
int {p}_reset({p}_state *state, const double *theta);
"
            )
            .expect("a String");
        }
        let doc_state = if rational {
            " The filter is state's (see\n * {p}_reset); theta's θ_b weight the numerator."
                .replace("{p}", p)
        } else {
            String::new()
        };
        write!(
            h,
            "
/* One sample of the feedforward: r[c][d] is derivative d of channel c at t + {shift}·Ts,
 * theta holds {nth} values in name order, f receives {nu}.{doc_state} */
void {p}_feedforward(const double r[{nch}][{nder}], const double *theta,{state_arg} double *f);

#ifdef __cplusplus
}}
#endif

#endif /* {guard} */
",
            shift = m("SHIFT"),
        )
        .expect("a String");

        let mut c = format!(
            "/* {p}.c: generated by milc {}; see {p}.h. No allocation, no writable globals. */\n\
             #include <math.h>\n#include \"{p}.h\"\n\n",
            env!("CARGO_PKG_VERSION")
        );
        let strings = |v: Vec<&str>| {
            let items: Vec<String> = v.iter().map(|s| format!("    {}", c_string(s))).collect();
            items.join(",\n")
        };
        let values: Vec<String> = e.theta.iter().map(|v| format!("    {v:?}")).collect();
        write!(
            c,
            "const double {p}_theta_default[{nth}] = {{\n{}\n}};\n\
             const char *const {p}_theta_names[{nth}] = {{\n{}\n}};\n\
             const char *const {p}_theta_units[{nth}] = {{\n{}\n}};\n\
             const char *const {p}_channels[{nch}] = {{\n{}\n}};\n\
             const char *const {p}_rows[{nu}] = {{\n{}\n}};\n\n",
            values.join(",\n"),
            strings(self.p.names.iter().map(String::as_str).collect()),
            strings(e.units.iter().map(String::as_str).collect()),
            strings(e.channels.iter().map(String::as_str).collect()),
            strings(e.basis.rows.iter().map(String::as_str).collect()),
        )
        .expect("a String");
        write!(
            c,
            "int {p}_spec_hash_matches(const char *hash)
{{
    const char *want = {};
    if (hash == 0) {{
        return 0;
    }}
    while (*want != '\\0' && *hash == *want) {{
        ++hash;
        ++want;
    }}
    return *want == '\\0' && *hash == '\\0';
}}

",
            m("SPEC_HASH")
        )
        .expect("a String");
        if u.functions.iter().any(|&f| FUNCTIONS[f] == "sign") {
            write!(
                c,
                "/* sign(x): 1, -1, or 0 at 0 (and for NaN), as milc evaluates it */
static double {p}_sign(double x)
{{
    return x > 0.0 ? 1.0 : (x < 0.0 ? -1.0 : 0.0);
}}

"
            )
            .expect("a String");
        }
        if u.powi {
            write!(
                c,
                "/* a^b for an integer b by binary powering, the multiplications of milc's powi */
static double {p}_powi(double a, int b)
{{
    unsigned int n = b < 0 ? 0u - (unsigned int)b : (unsigned int)b;
    double r = 1.0;
    for (;;) {{
        if (n & 1u) {{
            r *= a;
        }}
        n >>= 1;
        if (n == 0u) {{
            break;
        }}
        a *= a;
    }}
    return b < 0 ? 1.0 / r : r;
}}

"
            )
            .expect("a String");
        }
        if rational {
            c.push_str(&self.c_reset(e.basis.rows.len()));
        }
        write!(
            c,
            "void {p}_feedforward(const double r[{nch}][{nder}], const double *theta,{state_arg} \
             double *f)\n{{\n"
        )
        .expect("a String");
        if !u.reference {
            c.push_str("    (void)r;\n");
        }
        c.push_str(&self.definitions("    "));
        if rational {
            write!(
                c,
                "    double g[{nu}];
    int u;
    if (!state->ok) {{
        for (u = 0; u < {nu}; ++u) {{
            f[u] = 0.0;
        }}
        return;
    }}
{}    for (u = 0; u < {nu}; ++u) {{
        double *y = state->y[u];
        const double *c = state->c[u];
        double v = c[0] * g[u];
        int i;
        for (i = 1; i <= state->deg[u]; ++i) {{
            v -= c[i] * y[i - 1];
        }}
        f[u] = state->lead[u] == 0 ? v : y[state->lead[u] - 1];
        for (i = 3; i > 0; --i) {{
            y[i] = y[i - 1];
        }}
        y[0] = v;
    }}
",
                self.rows("g", "    ")
            )
            .expect("a String");
        } else {
            c.push_str(&self.rows("f", "    "));
        }
        c.push_str("}\n");
        Ok(vec![
            File {
                name: format!("{p}.h"),
                text: h,
            },
            File {
                name: format!("{p}.c"),
                text: c,
            },
        ])
    }

    /// α per row from θ_a, as statements assigning `a[l]` (then `check(row)`).
    fn alpha(&self, row: usize, indent: &str) -> String {
        let den = self.e.denominator.expect("a rational basis");
        let nb = self.e.basis.columns.len();
        let mut out = String::new();
        for l in 0..NLAG {
            let terms: Vec<String> = den
                .columns
                .iter()
                .enumerate()
                .filter(|(_, col)| col[row][l] != 0.0)
                .map(|(k, col)| format!("theta[{}] * {}", nb + k, num(col[row][l])))
                .collect();
            let base = num(den.base[row][l]);
            let v = if terms.is_empty() {
                base
            } else {
                format!("({}) + {base}", terms.join(" + "))
            };
            writeln!(out, "{indent}a[{l}] = {v};").expect("a String");
        }
        out
    }

    fn c_reset(&self, nu: usize) -> String {
        let p = self.prefix;
        let mut rows = String::new();
        for row in 0..nu {
            write!(
                rows,
                "{}    if (!{p}_filter(a, state, {row})) {{\n        return {};\n    }}\n",
                self.alpha(row, "    "),
                row + 1
            )
            .expect("a String");
        }
        format!(
            "/* Row u's filter from its coefficients a[l] of f[t + l - 2]: 0 unless the inverse is
 * causal (the highest lag L with a non-zero coefficient is >= 0) and stable (every root of
 * the polynomial inside the unit circle: a Schur-Cohn test). */
static int {p}_filter(const double a[5], {p}_state *state, int u)
{{
    double p[5];
    int lead = 4, deg, i, k;
    while (lead >= 2 && a[lead] == 0.0) {{
        --lead;
    }}
    if (lead < 2) {{
        return 0;
    }}
    deg = lead;
    for (i = 0; i <= deg; ++i) {{
        p[i] = a[lead - i];
    }}
    for (k = deg; k > 0; --k) {{
        const double rc = p[k] / p[0];
        double q[5];
        if (!(fabs(rc) < 1.0)) {{
            return 0;
        }}
        for (i = 0; i < k; ++i) {{
            q[i] = p[i] - rc * p[k - i];
        }}
        for (i = 0; i < k; ++i) {{
            p[i] = q[i];
        }}
    }}
    state->c[u][0] = 1.0 / a[lead];
    for (i = 1; i <= deg; ++i) {{
        state->c[u][i] = a[lead - i] / a[lead];
    }}
    state->lead[u] = lead - 2;
    state->deg[u] = deg;
    return 1;
}}

int {p}_reset({p}_state *state, const double *theta)
{{
    double a[5];
    int u, i;
    state->ok = 0;
    for (u = 0; u < {nu}; ++u) {{
        for (i = 0; i < 5; ++i) {{
            state->c[u][i] = 0.0;
        }}
        for (i = 0; i < 4; ++i) {{
            state->y[u][i] = 0.0;
        }}
        state->lead[u] = 0;
        state->deg[u] = 0;
    }}
{rows}    state->ok = 1;
    return 0;
}}

",
            nu = self.macro_("NU"),
        )
    }

    // ---- Rust ---------------------------------------------------------------------------
    fn rust_files(&self) -> Result<Vec<File>> {
        let u = Uses::of(self.p);
        let libm = u.libm()?;
        let e = self.e;
        let rational = self.p.rational;
        let mut s = String::new();
        for line in self.about() {
            writeln!(s, "{}", format!("//! {line}").trim_end()).expect("a String");
        }
        write!(
            s,
            "//!
//! `no_std`: only `core`, no allocation, no statics written; the math functions link
//! against the C math library (libm).
#![allow(clippy::all, dead_code, non_snake_case, unused_parens)]

/// Reference channels (`r[c]`).
pub const NCH: usize = {};
/// Derivatives per channel (`r[c][d]`: pos, vel, acc, jerk, snap).
pub const NDER: usize = {};
/// Inputs (`f[u]`).
pub const NU: usize = {};
/// Parameters θ.
pub const NTHETA: usize = {};
/// The preview in samples: `r` is the reference at `t + SHIFT·Ts`.
pub const SHIFT: f64 = {:?};
/// The spec's hash: a θ file's `\"spec_hash\"` must equal it.
pub const SPEC_HASH: &str = {:?};
/// θ as exported, in name order.
pub const THETA_DEFAULT: [f64; NTHETA] = [{}];
/// θ's names.
pub const THETA_NAMES: [&str; NTHETA] = [{}];
/// θ's units (`\"\"` where unknown).
pub const THETA_UNITS: [&str; NTHETA] = [{}];
/// The reference channels.
pub const CHANNELS: [&str; NCH] = [{}];
/// The inputs.
pub const ROWS: [&str; NU] = [{}];

/// Whether `hash` (a θ file's `\"spec_hash\"`) is [`SPEC_HASH`].
pub fn spec_hash_matches(hash: &str) -> bool {{
    hash == SPEC_HASH
}}
",
            e.channels.len(),
            ORDERS.len(),
            e.basis.rows.len(),
            e.theta.len(),
            e.shift,
            e.spec_hash,
            debug_list(e.theta),
            debug_list(&self.p.names),
            debug_list(e.units),
            debug_list(e.channels),
            debug_list(&e.basis.rows),
        )
        .expect("a String");
        let fabs = u.functions.iter().any(|&f| FUNCTIONS[f] == "abs") || rational;
        if !libm.is_empty() {
            s.push_str("\nmod m {\n    unsafe extern \"C\" {\n");
            for f in &libm {
                let args = if *f == "pow" {
                    "x: f64, y: f64"
                } else {
                    "x: f64"
                };
                writeln!(s, "        pub safe fn {f}({args}) -> f64;").expect("a String");
            }
            s.push_str("    }\n}\n");
        }
        if u.functions.iter().any(|&f| FUNCTIONS[f] == "sign") {
            s.push_str(
                "
/// sign(x): 1, -1, or 0 at 0 (and for NaN), as milc evaluates it.
#[inline]
fn sign(x: f64) -> f64 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else {
        0.0
    }
}
",
            );
        }
        if fabs {
            s.push_str(
                "
#[inline]
fn fabs(x: f64) -> f64 {
    f64::from_bits(x.to_bits() & 0x7fff_ffff_ffff_ffff)
}
",
            );
        }
        if u.powi {
            s.push_str(
                "
/// a^b for an integer b by binary powering, the multiplications of `f64::powi`.
#[inline]
fn powi(mut a: f64, b: i32) -> f64 {
    let mut n = b.unsigned_abs();
    let mut r = 1.0;
    loop {
        if n & 1 != 0 {
            r *= a;
        }
        n >>= 1;
        if n == 0 {
            break;
        }
        a *= a;
    }
    if b < 0 {
        1.0 / r
    } else {
        r
    }
}
",
            );
        }
        if rational {
            s.push_str(&self.rust_reset(e.basis.rows.len()));
        }
        let (state_arg, doc_state) = if rational {
            (
                " state: &mut State,",
                "\n/// The filter is `state`'s (see [`reset`]); `theta`'s θ_b weight the numerator.",
            )
        } else {
            ("", "")
        };
        write!(
            s,
            "
/// One sample of the feedforward: `r[c][d]` is derivative `d` of channel `c` at
/// `t + SHIFT·Ts`, `theta` in name order, `f` receives the inputs.{doc_state}
pub fn feedforward(r: &[[f64; NDER]; NCH], theta: &[f64; NTHETA],{state_arg} f: &mut [f64; NU]) {{
"
        )
        .expect("a String");
        if !u.reference {
            s.push_str("    let _ = r;\n");
        }
        if rational {
            s.push_str(
                "    if !state.ok {
        *f = [0.0; NU];
        return;
    }
",
            );
        }
        s.push_str(&self.definitions("    "));
        if rational {
            write!(
                s,
                "    let mut g = [0.0f64; NU];
{}    for u in 0..NU {{
        let (c, y) = (&state.c[u], &mut state.y[u]);
        let mut v = c[0] * g[u];
        for i in 1..=state.deg[u] {{
            v -= c[i] * y[i - 1];
        }}
        f[u] = if state.lead[u] == 0 {{ v }} else {{ y[state.lead[u] - 1] }};
        y.copy_within(0..3, 1);
        y[0] = v;
    }}
",
                self.rows("g", "    ")
            )
            .expect("a String");
        } else {
            s.push_str(&self.rows("f", "    "));
        }
        s.push_str("}\n");
        Ok(vec![File {
            name: format!("{}.rs", self.prefix),
            text: s,
        }])
    }

    fn rust_reset(&self, nu: usize) -> String {
        let mut rows = String::new();
        for row in 0..nu {
            write!(
                rows,
                "{}    if !filter(&a, state, {row}) {{\n        return Err({row});\n    }}\n",
                self.alpha(row, "    ")
            )
            .expect("a String");
        }
        format!(
            "
/// The state of A(θ_a)⁻¹, one per feedforward stream, owned by the caller: set it with
/// [`reset`] before the first sample of a move (and whenever θ changes).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct State {{
    c: [[f64; 5]; NU],
    y: [[f64; 4]; NU],
    lead: [usize; NU],
    deg: [usize; NU],
    ok: bool,
}}

impl State {{
    /// A state that gives 0 until [`reset`].
    pub const fn new() -> State {{
        State {{
            c: [[0.0; 5]; NU],
            y: [[0.0; 4]; NU],
            lead: [0; NU],
            deg: [0; NU],
            ok: false,
        }}
    }}
}}

impl Default for State {{
    fn default() -> State {{
        State::new()
    }}
}}

/// Row `u`'s filter from its coefficients `a[l]` of `f[t + l - 2]`: false unless the inverse
/// is causal (the highest lag with a non-zero coefficient is >= 0) and stable (every root of
/// the polynomial inside the unit circle: a Schur-Cohn test).
fn filter(a: &[f64; 5], state: &mut State, u: usize) -> bool {{
    let Some(lead) = (2..5).rev().find(|&i| a[i] != 0.0) else {{
        return false;
    }};
    let deg = lead;
    let mut p = [0.0f64; 5];
    for i in 0..=deg {{
        p[i] = a[lead - i];
    }}
    for k in (1..=deg).rev() {{
        let rc = p[k] / p[0];
        if !(fabs(rc) < 1.0) {{
            return false;
        }}
        let mut q = [0.0f64; 5];
        for i in 0..k {{
            q[i] = p[i] - rc * p[k - i];
        }}
        p[..k].copy_from_slice(&q[..k]);
    }}
    state.c[u][0] = 1.0 / a[lead];
    for i in 1..=deg {{
        state.c[u][i] = a[lead - i] / a[lead];
    }}
    state.lead[u] = lead - 2;
    state.deg[u] = deg;
    true
}}

/// Zero `state` and set the filter from `theta`'s θ_a: `Err(u)` for the first row `u` where
/// A(θ_a)⁻¹ is not causal and stable ([`feedforward`] then gives 0).
pub fn reset(state: &mut State, theta: &[f64; NTHETA]) -> Result<(), usize> {{
    *state = State::new();
    let mut a = [0.0f64; 5];
{rows}    state.ok = true;
    Ok(())
}}
"
        )
    }
}

/// The files of `e` in `lang`, named after `prefix` (C: `PREFIX.h`, `PREFIX.c`; Rust:
/// `PREFIX.rs`). Every check runs first: a spec the target cannot express (a name that is not
/// a reference derivative, a constant or a definition, a signal exponent, a non-finite
/// number, a rational basis whose denominator's inverse is not causal and stable at θ) is an
/// error, and no text is produced.
pub fn generate(e: &Export<'_>, lang: Lang, prefix: &str) -> Result<Vec<File>> {
    check_prefix(prefix)?;
    let p = program(e)?;
    let w = Writer {
        e,
        p: &p,
        lang,
        prefix,
    };
    match lang {
        Lang::C => w.c_files(),
        Lang::Rust => w.rust_files(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(defs: &[(&str, &str)], cols: &[(&str, &[Option<&str>])]) -> BasisSpec {
        let t = |x: &str| Term::parse(x).unwrap();
        BasisSpec {
            rows: vec!["fx".into(), "fy".into()],
            definitions: defs.iter().map(|(k, v)| (k.to_string(), t(v))).collect(),
            columns: cols
                .iter()
                .map(|(k, terms)| (k.to_string(), terms.iter().map(|x| x.map(t)).collect()))
                .collect(),
        }
    }

    fn export<'a>(
        s: &'a BasisSpec,
        channels: &'a [String],
        consts: &'a [(String, f64)],
        theta: &'a [f64],
        units: &'a [String],
    ) -> Export<'a> {
        Export {
            basis: s,
            channels,
            constants: consts,
            shift: 0.5,
            theta,
            units,
            spec_hash: "00ff",
            denominator: None,
        }
    }

    fn text(files: &[File], name: &str) -> String {
        files.iter().find(|f| f.name == name).unwrap().text.clone()
    }

    #[test]
    fn constants_fold_and_only_needed_definitions_are_emitted() {
        let s = spec(
            &[
                ("half", "l/2"),
                ("gamma", "-pos_z*half"),
                ("unused", "sqrt(vel_z)"),
            ],
            &[
                ("a", &[Some("gamma^2 + 2^3"), None]),
                ("b", &[Some("sign(vel_z)"), Some("acc_z^0.5*abs(half)")]),
            ],
        );
        let ch = ["z".to_string()];
        let consts = [("l".to_string(), 0.25)];
        let units = [String::new(), "kg".into()];
        let e = export(&s, &ch, &consts, &[1.0, 2.0], &units);
        let c = text(&generate(&e, Lang::C, "ff").unwrap(), "ff.c");
        assert!(
            c.contains("const double d_gamma = (-r[0][0]) * 0.125;"),
            "{c}"
        );
        assert!(!c.contains("unused") && !c.contains("sqrt"), "{c}");
        assert!(
            c.contains("f[0] = theta[0] * (ff_powi(d_gamma, 2) + 8.0)"),
            "{c}"
        );
        assert!(
            c.contains("f[1] = theta[1] * (pow(r[0][2], 0.5) * 0.125);"),
            "{c}"
        );
        assert!(c.contains("static double ff_sign") && c.contains("static double ff_powi"));
        let h = text(&generate(&e, Lang::C, "ff").unwrap(), "ff.h");
        assert!(
            h.contains("#define FF_NTHETA 2") && h.contains("[1] b [kg] = 2.0"),
            "{h}"
        );
        let rs = text(&generate(&e, Lang::Rust, "ff").unwrap(), "ff.rs");
        assert!(rs.contains("let d_gamma = (-r[0][0]) * 0.125;"), "{rs}");
        assert!(
            rs.contains("pub safe fn pow(x: f64, y: f64) -> f64;"),
            "{rs}"
        );
        assert!(!rs.contains("fn sqrt"), "{rs}");
    }

    #[test]
    fn what_the_target_cannot_express_is_an_error() {
        let ch = ["x".to_string()];
        let units = [String::new()];
        let cases = [
            ("vel_x^pos_x", "an exponent must be a number or a constant"),
            ("acc_q", "unknown name \"acc_q\""),
            ("acc_x*1e999", "not finite"),
        ];
        for (term, want) in cases {
            let s = spec(&[], &[("a", &[Some(term), None])]);
            let e = export(&s, &ch, &[], &[1.0], &units);
            let err = generate(&e, Lang::C, "ff").unwrap_err().to_string();
            assert!(err.contains(want), "{term}: {err}");
        }
        let s = spec(&[], &[("a", &[Some("acc_x"), None])]);
        let e = export(&s, &ch, &[], &[1.0], &units);
        for bad in ["1ff", "type", "a-b", ""] {
            let err = generate(&e, Lang::Rust, bad).unwrap_err().to_string();
            assert!(err.starts_with("prefix:"), "{err}");
        }
        let e = export(&s, &ch, &[], &[f64::NAN], &units);
        let err = generate(&e, Lang::C, "ff").unwrap_err().to_string();
        assert!(
            err.contains("theta is not finite at index 0 (\"a\")"),
            "{err}"
        );
        assert!(Lang::parse("fortran")
            .unwrap_err()
            .to_string()
            .contains("\"rust\""));
    }

    fn alpha_of_roots(roots: &[f64]) -> [f64; NLAG] {
        // q^2 a(q) = Π (q − z_i), degree 4: α at lag l is the coefficient of q^(l + 2)
        let mut p = vec![1.0];
        for z in roots {
            let mut n = vec![0.0; p.len() + 1];
            for (i, c) in p.iter().enumerate() {
                n[i] += c;
                n[i + 1] -= c * z;
            }
            p = n;
        }
        let mut a = [0.0; NLAG];
        for (j, c) in p.iter().enumerate() {
            a[roots.len() - j] = *c;
        }
        a
    }

    #[test]
    fn the_inverse_is_causal_and_stable_exactly_when_every_root_is_inside() {
        assert_eq!(
            causal_inverse(&alpha_of_roots(&[0.5, -0.9, 0.2, 0.0])),
            Ok((2, 4))
        );
        assert_eq!(
            causal_inverse(&alpha_of_roots(&[0.99, 0.0, 0.3])),
            Ok((1, 3))
        );
        assert_eq!(
            causal_inverse(&alpha_of_roots(&[0.5, 1.01, 0.2, 0.1])),
            Err(false)
        );
        assert_eq!(
            causal_inverse(&alpha_of_roots(&[0.5, -1.0, 0.2])),
            Err(false)
        );
        assert_eq!(causal_inverse(&[1.0, 0.5, 0.0, 0.0, 0.0]), Err(true));
        assert_eq!(causal_inverse(&[0.0, 0.0, 1.0, 0.0, 0.0]), Ok((0, 2)));
        assert_eq!(causal_inverse(&[0.0, 0.0, f64::NAN, 1.0, 0.0]), Err(false));
    }

    #[test]
    fn a_rational_basis_needs_a_causal_stable_denominator() {
        let s = spec(&[], &[("b", &[Some("acc_x"), Some("vel_x")])]);
        let ch = ["x".to_string()];
        let units = vec![String::new(); 2];
        let stable = alpha_of_roots(&[0.5, 0.2, 0.0]);
        let mut col = stable;
        col[LAG] -= 1.0; // base δ0 + θ_a·col = stable at θ_a = 1
        let den = Denominator {
            names: vec!["a".into()],
            described: vec!["fx: acc".into()],
            base: vec![[0.0, 0.0, 1.0, 0.0, 0.0]; 2],
            columns: vec![vec![col, [0.0; NLAG]]],
        };
        let mut e = export(&s, &ch, &[], &[1.0, 1.0], &units);
        e.denominator = Some(&den);
        let files = generate(&e, Lang::C, "ff").unwrap();
        assert!(text(&files, "ff.h").contains("int ff_reset(ff_state *state"));
        assert!(generate(&e, Lang::Rust, "ff").is_ok());
        let theta = [1.0, 5.0];
        e.theta = &theta;
        let err = generate(&e, Lang::C, "ff").unwrap_err().to_string();
        assert!(
            err.contains("row \"fx\"") && err.contains("outside the unit"),
            "{err}"
        );
    }
}
