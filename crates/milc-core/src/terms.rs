//! Terms: small expressions over the signals of a reference, and bases evaluated from them.
//!
//! A basis column puts one *term* on each input row (II.8): `f = Ψθ` with
//! `Ψ[:, row, k] = term_{k,row}(r)`. A term is an expression in this grammar:
//!
//! ```text
//! expr    := product (('+' | '-') product)*
//! product := unary (('*' | '/') unary)*
//! unary   := ('-' | '+') unary | power
//! power   := atom (('^' | '**') unary)?        exponent: a scalar (number or constant)
//! atom    := number | name | name '(' expr ')' | '(' expr ')'
//! ```
//!
//! A term is at most [`MAX_TERM_CHARS`] characters long and nests at most [`MAX_TERM_DEPTH`]
//! levels (parentheses, function calls, exponents); sums and products are flat chains, so
//! neither parsing nor evaluation recurses deeper than that.
//!
//! Functions: `sign` (0 at 0), `abs`, `sin`, `cos`, `tanh`, `exp`, `sqrt`. Names are the
//! signals and constants of a [`Scope`]: for a reference with channel names `x, y, …` the
//! derivatives `pos_x, vel_x, acc_x, jerk_x, snap_x, …` (see [`Scope::from_derivatives`]),
//! plus named signals and constants the caller adds, plus a basis's definitions (derived
//! signals such as a pivot angle, evaluated in order). Examples: `acc_x`, `vel_y^2`,
//! `sign(vel_y)`, `-9.81*pos_gamma`, `acc_y*cos(pos_gamma) + g*sin(pos_gamma)`.

use std::borrow::Cow;
use std::cell::OnceCell;
use std::collections::{HashMap, HashSet};

use crate::error::{CoreError, Result};

/// Functions a term may call.
pub const FUNCTIONS: [&str; 7] = ["sign", "abs", "sin", "cos", "tanh", "exp", "sqrt"];

/// Constants every scope knows; a signal, constant or definition may not take their names.
pub const BUILTIN_CONSTANTS: [(&str, f64); 1] = [("pi", std::f64::consts::PI)];

/// The longest term, in characters.
pub const MAX_TERM_CHARS: usize = 10_000;
/// The deepest nesting of a term: parentheses, function calls and exponents inside each other.
pub const MAX_TERM_DEPTH: usize = 100;

/// The derivative orders a reference provides, in order 0..4.
pub const ORDERS: [&str; 5] = ["pos", "vel", "acc", "jerk", "snap"];

#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Op {
    Add,
    Sub,
    Mul,
    Div,
}

#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Node {
    Num(f64),
    Var(String),
    Neg(Box<Node>),
    /// `first op₁ x₁ op₂ x₂ …`, evaluated left to right (a flat sum or product).
    Chain(Box<Node>, Vec<(Op, Node)>),
    Pow(Box<Node>, Box<Node>),
    Call(usize, Box<Node>),
}

/// A parsed term (see the module docs for the grammar).
#[derive(Debug, Clone, PartialEq)]
pub struct Term {
    text: String,
    root: Node,
}

#[derive(Debug, Clone, PartialEq)]
enum Tok {
    Num(f64),
    Name(String),
    Sym(char),
    Pow,
    End,
}

struct Parser<'a> {
    text: &'a str,
    toks: Vec<(Tok, usize)>,
    at: usize,
    depth: usize,
}

fn is_name_start(c: char) -> bool {
    c.is_ascii_alphabetic() || c == '_'
}

fn is_name_char(c: char) -> bool {
    c.is_ascii_alphanumeric() || c == '_'
}

/// True when `name` can be written in a term (letters, digits and `_`, not starting with a
/// digit, not a function name).
pub fn is_name(name: &str) -> bool {
    let mut cs = name.chars();
    cs.next().is_some_and(is_name_start) && cs.all(is_name_char) && !FUNCTIONS.contains(&name)
}

/// A term quoted for a message: in full up to 80 characters, else its first 60 and its length.
fn shown(text: &str) -> String {
    let count = text.chars().count();
    if count <= 80 {
        format!("{text:?}")
    } else {
        let head: String = text.chars().take(60).collect();
        format!("{head:?}… ({count} characters)")
    }
}

fn tokenize(text: &str) -> Result<Vec<(Tok, usize)>> {
    let err = |pos: usize, msg: &str| {
        CoreError::invalid(
            &format!("term {}", shown(text)),
            format!("{msg} at position {pos}"),
        )
    };
    let b: Vec<char> = text.chars().collect();
    let mut toks = Vec::new();
    let mut i = 0;
    while i < b.len() {
        let c = b[i];
        if c.is_whitespace() {
            i += 1;
        } else if c.is_ascii_digit()
            || (c == '.' && b.get(i + 1).is_some_and(|d| d.is_ascii_digit()))
        {
            let s = i;
            while i < b.len() && (b[i].is_ascii_digit() || b[i] == '.') {
                i += 1;
            }
            if i < b.len() && (b[i] == 'e' || b[i] == 'E') {
                let mut j = i + 1;
                if j < b.len() && (b[j] == '+' || b[j] == '-') {
                    j += 1;
                }
                if j < b.len() && b[j].is_ascii_digit() {
                    i = j;
                    while i < b.len() && b[i].is_ascii_digit() {
                        i += 1;
                    }
                }
            }
            let lit: String = b[s..i].iter().collect();
            let v: f64 = lit
                .parse()
                .map_err(|_| err(s, &format!("bad number {lit:?}")))?;
            toks.push((Tok::Num(v), s));
        } else if is_name_start(c) {
            let s = i;
            while i < b.len() && is_name_char(b[i]) {
                i += 1;
            }
            toks.push((Tok::Name(b[s..i].iter().collect()), s));
        } else if c == '*' && b.get(i + 1) == Some(&'*') {
            toks.push((Tok::Pow, i));
            i += 2;
        } else if c == '^' {
            toks.push((Tok::Pow, i));
            i += 1;
        } else if "+-*/()".contains(c) {
            toks.push((Tok::Sym(c), i));
            i += 1;
        } else {
            return Err(err(i, &format!("unexpected character {c:?}")));
        }
    }
    toks.push((Tok::End, b.len()));
    Ok(toks)
}

impl Parser<'_> {
    fn peek(&self) -> &Tok {
        &self.toks[self.at].0
    }
    fn pos(&self) -> usize {
        self.toks[self.at].1
    }
    fn next(&mut self) -> Tok {
        let t = self.toks[self.at].0.clone();
        if self.at + 1 < self.toks.len() {
            self.at += 1;
        }
        t
    }
    fn fail(&self, msg: &str) -> CoreError {
        let pos = self.pos();
        let at = if matches!(self.peek(), Tok::End) {
            "at the end".to_string()
        } else {
            format!("at position {pos}")
        };
        CoreError::invalid(&format!("term {}", shown(self.text)), format!("{msg} {at}"))
    }
    /// One nesting level deeper (a parenthesis, call or exponent), bounded.
    fn enter(&mut self) -> Result<()> {
        self.depth += 1;
        if self.depth > MAX_TERM_DEPTH {
            return Err(self.fail(&format!(
                "nested deeper than {MAX_TERM_DEPTH} levels (parentheses, calls, exponents)"
            )));
        }
        Ok(())
    }
    fn chain(
        &mut self,
        item: fn(&mut Self) -> Result<Node>,
        op: fn(&Tok) -> Option<Op>,
    ) -> Result<Node> {
        let first = item(self)?;
        let mut rest = Vec::new();
        while let Some(o) = op(self.peek()) {
            self.next();
            rest.push((o, item(self)?));
        }
        Ok(if rest.is_empty() {
            first
        } else {
            Node::Chain(Box::new(first), rest)
        })
    }
    fn expr(&mut self) -> Result<Node> {
        self.chain(Self::product, |t| match t {
            Tok::Sym('+') => Some(Op::Add),
            Tok::Sym('-') => Some(Op::Sub),
            _ => None,
        })
    }
    fn product(&mut self) -> Result<Node> {
        self.chain(Self::unary, |t| match t {
            Tok::Sym('*') => Some(Op::Mul),
            Tok::Sym('/') => Some(Op::Div),
            _ => None,
        })
    }
    fn unary(&mut self) -> Result<Node> {
        // signs in a row, counted (no recursion per sign)
        let mut negate = false;
        loop {
            match self.peek() {
                Tok::Sym('-') => negate = !negate,
                Tok::Sym('+') => {}
                _ => break,
            }
            self.next();
        }
        let v = self.power()?;
        Ok(if negate { Node::Neg(Box::new(v)) } else { v })
    }
    fn power(&mut self) -> Result<Node> {
        let base = self.atom()?;
        if matches!(self.peek(), Tok::Pow) {
            self.next();
            self.enter()?;
            let exp = self.unary()?;
            self.depth -= 1;
            return Ok(Node::Pow(Box::new(base), Box::new(exp)));
        }
        Ok(base)
    }
    fn atom(&mut self) -> Result<Node> {
        match self.peek().clone() {
            Tok::Num(v) => {
                self.next();
                Ok(Node::Num(v))
            }
            Tok::Name(name) => {
                self.next();
                if matches!(self.peek(), Tok::Sym('(')) {
                    let Some(f) = FUNCTIONS.iter().position(|&g| g == name) else {
                        return Err(CoreError::invalid(
                            &format!("term {}", shown(self.text)),
                            format!("unknown function {name:?}; functions are {FUNCTIONS:?}"),
                        ));
                    };
                    self.next();
                    self.enter()?;
                    let arg = self.expr()?;
                    if !matches!(self.peek(), Tok::Sym(')')) {
                        return Err(self.fail("expected ')'"));
                    }
                    self.next();
                    self.depth -= 1;
                    return Ok(Node::Call(f, Box::new(arg)));
                }
                if FUNCTIONS.contains(&name.as_str()) {
                    return Err(CoreError::invalid(
                        &format!("term {}", shown(self.text)),
                        format!("{name:?} is a function: write {name}(…)"),
                    ));
                }
                Ok(Node::Var(name))
            }
            Tok::Sym('(') => {
                self.next();
                self.enter()?;
                let e = self.expr()?;
                if !matches!(self.peek(), Tok::Sym(')')) {
                    return Err(self.fail("expected ')'"));
                }
                self.next();
                self.depth -= 1;
                Ok(e)
            }
            _ => Err(self.fail("expected a number, a name, a function call or '('")),
        }
    }
}

/// A value during evaluation: a scalar, a signal of the scope (borrowed), or one computed.
#[derive(Debug, Clone)]
enum Val<'s> {
    S(f64),
    R(&'s [f64]),
    V(Vec<f64>),
}

fn map1(v: Val<'_>, f: impl Fn(f64) -> f64) -> Val<'static> {
    match v {
        Val::S(a) => Val::S(f(a)),
        Val::R(a) => Val::V(a.iter().map(|&x| f(x)).collect()),
        Val::V(mut a) => {
            a.iter_mut().for_each(|x| *x = f(*x));
            Val::V(a)
        }
    }
}

fn map2(a: Val<'_>, b: Val<'_>, f: impl Fn(f64, f64) -> f64) -> Val<'static> {
    match (a, b) {
        (Val::S(x), Val::S(y)) => Val::S(f(x, y)),
        (Val::V(mut x), Val::S(y)) => {
            x.iter_mut().for_each(|v| *v = f(*v, y));
            Val::V(x)
        }
        (Val::S(x), Val::V(mut y)) => {
            y.iter_mut().for_each(|v| *v = f(x, *v));
            Val::V(y)
        }
        (Val::V(mut x), Val::V(y)) => {
            x.iter_mut().zip(&y).for_each(|(v, w)| *v = f(*v, *w));
            Val::V(x)
        }
        (Val::V(mut x), Val::R(y)) => {
            x.iter_mut().zip(y).for_each(|(v, w)| *v = f(*v, *w));
            Val::V(x)
        }
        (Val::R(x), Val::V(mut y)) => {
            y.iter_mut().zip(x).for_each(|(w, v)| *w = f(*v, *w));
            Val::V(y)
        }
        (Val::R(x), Val::S(y)) => Val::V(x.iter().map(|&v| f(v, y)).collect()),
        (Val::S(x), Val::R(y)) => Val::V(y.iter().map(|&v| f(x, v)).collect()),
        (Val::R(x), Val::R(y)) => Val::V(x.iter().zip(y).map(|(&v, &w)| f(v, w)).collect()),
    }
}

fn sign(x: f64) -> f64 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// The error of a power whose exponent is a signal (`text` the term).
pub(crate) fn signal_exponent(text: &str) -> CoreError {
    CoreError::invalid(
        &format!("term {}", shown(text)),
        "an exponent must be a number or a constant, not a signal",
    )
}

/// `x^e` is `x.powi(k)` for an integral exponent `|e| <= 64`, else `x.powf(e)`.
pub(crate) fn integer_exponent(e: f64) -> Option<i32> {
    (e.fract() == 0.0 && e.abs() <= 64.0).then_some(e as i32)
}

impl Term {
    /// Parse `text`; the error says what was expected where.
    pub fn parse(text: &str) -> Result<Term> {
        if text.trim().is_empty() {
            return Err(CoreError::invalid(
                "term",
                "empty; expected an expression such as \"acc_x\"",
            ));
        }
        let chars = text.chars().count();
        if chars > MAX_TERM_CHARS {
            return Err(CoreError::invalid(
                &format!("term {}", shown(text)),
                format!(
                    "longer than the {MAX_TERM_CHARS} characters a term may have; split it \
                     into definitions"
                ),
            ));
        }
        let toks = tokenize(text)?;
        let mut p = Parser {
            text,
            toks,
            at: 0,
            depth: 0,
        };
        let root = p.expr()?;
        if !matches!(p.peek(), Tok::End) {
            return Err(p.fail("expected an operator"));
        }
        Ok(Term {
            text: text.to_string(),
            root,
        })
    }

    /// The text the term was parsed from.
    pub fn text(&self) -> &str {
        &self.text
    }

    /// The parsed expression tree.
    pub(crate) fn root(&self) -> &Node {
        &self.root
    }

    /// The subexpression `node` of this term as a term of its own (errors name this term).
    pub(crate) fn subterm(&self, node: &Node) -> Term {
        Term {
            text: self.text.clone(),
            root: node.clone(),
        }
    }

    /// The names the term refers to (distinct, in order of appearance).
    pub fn names(&self) -> Vec<String> {
        fn walk(n: &Node, out: &mut Vec<String>) {
            match n {
                Node::Num(_) => {}
                Node::Var(s) => {
                    if !out.contains(s) {
                        out.push(s.clone());
                    }
                }
                Node::Neg(a) | Node::Call(_, a) => walk(a, out),
                Node::Pow(a, b) => {
                    walk(a, out);
                    walk(b, out);
                }
                Node::Chain(a, rest) => {
                    walk(a, out);
                    rest.iter().for_each(|(_, b)| walk(b, out));
                }
            }
        }
        let mut out = Vec::new();
        walk(&self.root, &mut out);
        out
    }

    fn eval<'s>(&self, node: &Node, scope: &'s Scope<'_>) -> Result<Val<'s>> {
        Ok(match node {
            Node::Num(v) => Val::S(*v),
            Node::Var(name) => match scope.lookup(name) {
                Some(Lookup::Constant(v)) => Val::S(v),
                Some(Lookup::Signal(s)) => Val::R(s),
                None => return Err(scope.unknown(&self.text, name)),
            },
            Node::Neg(a) => map1(self.eval(a, scope)?, |x| -x),
            Node::Call(f, a) => {
                let v = self.eval(a, scope)?;
                match FUNCTIONS[*f] {
                    "sign" => map1(v, sign),
                    "abs" => map1(v, f64::abs),
                    "sin" => map1(v, f64::sin),
                    "cos" => map1(v, f64::cos),
                    "tanh" => map1(v, f64::tanh),
                    "exp" => map1(v, f64::exp),
                    _ => map1(v, f64::sqrt),
                }
            }
            Node::Chain(a, rest) => {
                let mut acc = self.eval(a, scope)?;
                for (op, b) in rest {
                    let y = self.eval(b, scope)?;
                    acc = match op {
                        Op::Add => map2(acc, y, |p, q| p + q),
                        Op::Sub => map2(acc, y, |p, q| p - q),
                        Op::Mul => map2(acc, y, |p, q| p * q),
                        Op::Div => map2(acc, y, |p, q| p / q),
                    };
                }
                acc
            }
            Node::Pow(a, b) => {
                let (x, y) = (self.eval(a, scope)?, self.eval(b, scope)?);
                let Val::S(e) = y else {
                    return Err(signal_exponent(&self.text));
                };
                match integer_exponent(e) {
                    Some(k) => map1(x, |v| v.powi(k)),
                    None => map1(x, |v| v.powf(e)),
                }
            }
        })
    }

    /// The term's `n` samples in `scope` (a constant term is broadcast). `what` names the
    /// term in a non-finite error, e.g. `column "kvx", row "fx"`.
    pub fn evaluate(&self, scope: &Scope<'_>, what: &str) -> Result<Vec<f64>> {
        let v = match self.eval(&self.root, scope)? {
            Val::S(c) => vec![c; scope.n],
            Val::R(v) => v.to_vec(),
            Val::V(v) => v,
        };
        if let Some(t) = v.iter().position(|x| !x.is_finite()) {
            return Err(CoreError::NonFinite {
                what: format!("term {}{what}", shown(&self.text)),
                at: crate::error::At::Sample(t),
                value: v[t],
            });
        }
        Ok(v)
    }

    /// The term's value when every name it uses is a constant of `scope`.
    pub fn evaluate_scalar(&self, scope: &Scope<'_>) -> Result<f64> {
        match self.eval(&self.root, scope)? {
            Val::S(c) if c.is_finite() => Ok(c),
            Val::S(c) => Err(CoreError::NonFinite {
                what: format!("term {}", shown(&self.text)),
                at: crate::error::At::Value,
                value: c,
            }),
            Val::R(_) | Val::V(_) => Err(CoreError::invalid(
                &format!("term {}", shown(&self.text)),
                "expected a constant expression, got one over signals",
            )),
        }
    }
}

enum Lookup<'s> {
    Constant(f64),
    Signal(&'s [f64]),
}

/// A signal of a scope.
#[derive(Debug, Clone)]
enum Signal<'a> {
    Values(Cow<'a, [f64]>),
    /// Every `stride`-th value of `data` from `start`, copied out on first use.
    Strided {
        data: &'a [f64],
        start: usize,
        stride: usize,
        cell: OnceCell<Vec<f64>>,
    },
    /// A definition that no term of the basis uses: known, never evaluated.
    Skipped,
}

/// The names a term can use: signals of `n` samples and constants.
#[derive(Debug, Clone)]
pub struct Scope<'a> {
    n: usize,
    signals: Vec<(String, Signal<'a>)>,
    constants: Vec<(String, f64)>,
    index: HashMap<String, (bool, usize)>,
}

impl<'a> Scope<'a> {
    /// A scope for signals of `n` samples that knows only the [`BUILTIN_CONSTANTS`].
    pub fn new(n: usize) -> Self {
        let constants: Vec<(String, f64)> = BUILTIN_CONSTANTS
            .iter()
            .map(|&(k, v)| (k.to_string(), v))
            .collect();
        let index = constants
            .iter()
            .enumerate()
            .map(|(i, (k, _))| (k.clone(), (false, i)))
            .collect();
        Scope {
            n,
            signals: Vec::new(),
            constants,
            index,
        }
    }

    fn push_signal(&mut self, name: &str, s: Signal<'a>) -> Result<()> {
        self.check_new(name)?;
        self.index
            .insert(name.to_string(), (true, self.signals.len()));
        self.signals.push((name.to_string(), s));
        Ok(())
    }

    /// The derivatives of a reference: `derivs` row-major `(5, n, c)` (order 0..4 = pos, vel,
    /// acc, jerk, snap), channel `ch` named `channels[ch]`, give the signals
    /// `{order}_{channel}` (each copied out of `derivs` when a term first uses it).
    pub fn from_derivatives(derivs: &'a [f64], n: usize, channels: &[String]) -> Result<Scope<'a>> {
        let c = channels.len();
        if derivs.len() != 5 * n * c {
            return Err(CoreError::shape(
                "derivs",
                format!("(5, {n}, {c}) = {} values", 5 * n * c),
                format!("{} values", derivs.len()),
            ));
        }
        crate::error::check_finite_rows("reference derivatives", derivs, c)?;
        let mut scope = Scope::new(n);
        for (ch, name) in channels.iter().enumerate() {
            if name.is_empty() || !name.chars().all(is_name_char) {
                return Err(CoreError::invalid(
                    "channels",
                    format!("{name:?} is not a name (letters, digits and '_')"),
                ));
            }
            for (k, order) in ORDERS.iter().enumerate() {
                let s = Signal::Strided {
                    data: derivs,
                    start: k * n * c + ch,
                    stride: c,
                    cell: OnceCell::new(),
                };
                scope.push_signal(&format!("{order}_{name}"), s)?;
            }
        }
        Ok(scope)
    }

    /// Number of samples of every signal.
    pub fn n(&self) -> usize {
        self.n
    }

    fn check_new(&self, name: &str) -> Result<()> {
        if !is_name(name) {
            return Err(CoreError::invalid(
                "signals",
                format!(
                    "{name:?} is not a usable name (letters, digits and '_', not starting with a \
                     digit, not one of {FUNCTIONS:?})"
                ),
            ));
        }
        if let Some((_, v)) = BUILTIN_CONSTANTS.iter().find(|(k, _)| *k == name) {
            return Err(CoreError::invalid(
                "signals",
                format!("{name:?} is a built-in constant ({v}); choose another name"),
            ));
        }
        if self.index.contains_key(name) {
            return Err(CoreError::invalid(
                "signals",
                format!("{name:?} is defined twice"),
            ));
        }
        Ok(())
    }

    /// Add a signal of `n` samples.
    pub fn add_signal(
        &mut self,
        name: &str,
        values: impl Into<std::borrow::Cow<'a, [f64]>>,
    ) -> Result<()> {
        self.check_new(name)?;
        let values = values.into();
        if values.len() != self.n {
            return Err(CoreError::shape(
                &format!("signal {name:?}"),
                format!("({},)", self.n),
                format!("({},)", values.len()),
            ));
        }
        if let Some(t) = values.iter().position(|v| !v.is_finite()) {
            return Err(CoreError::NonFinite {
                what: format!("signal {name:?}"),
                at: crate::error::At::Sample(t),
                value: values[t],
            });
        }
        self.push_signal(name, Signal::Values(values))
    }

    /// Add a constant.
    pub fn add_constant(&mut self, name: &str, value: f64) -> Result<()> {
        self.check_new(name)?;
        if !value.is_finite() {
            return Err(CoreError::NonFinite {
                what: format!("constant {name:?}"),
                at: crate::error::At::Value,
                value,
            });
        }
        self.index
            .insert(name.to_string(), (false, self.constants.len()));
        self.constants.push((name.to_string(), value));
        Ok(())
    }

    /// Evaluate `term` and add it as a signal (or a constant, when it is one) named `name`.
    pub fn define(&mut self, name: &str, term: &Term) -> Result<()> {
        self.check_new(name)?;
        let v = match term.eval(&term.root, self)? {
            Val::S(c) => return self.add_constant(name, c),
            Val::R(v) => v.to_vec(),
            Val::V(v) => v,
        };
        if let Some(t) = v.iter().position(|x| !x.is_finite()) {
            return Err(CoreError::NonFinite {
                what: format!("definition {name:?} = {}", shown(&term.text)),
                at: crate::error::At::Sample(t),
                value: v[t],
            });
        }
        self.add_signal(name, v)
    }

    fn lookup(&self, name: &str) -> Option<Lookup<'_>> {
        let &(signal, i) = self.index.get(name)?;
        if !signal {
            return Some(Lookup::Constant(self.constants[i].1));
        }
        match &self.signals[i].1 {
            Signal::Values(v) => Some(Lookup::Signal(v)),
            Signal::Strided {
                data,
                start,
                stride,
                cell,
            } => Some(Lookup::Signal(cell.get_or_init(|| {
                (0..self.n).map(|t| data[start + t * stride]).collect()
            }))),
            Signal::Skipped => None,
        }
    }

    /// Every name, signals first, in the order they were added.
    pub fn names(&self) -> Vec<&str> {
        self.signals
            .iter()
            .map(|(s, _)| s.as_str())
            .chain(self.constants.iter().map(|(s, _)| s.as_str()))
            .collect()
    }

    fn unknown(&self, text: &str, name: &str) -> CoreError {
        let known = self.names();
        let hint = crate::error::did_you_mean(name, known.iter().copied());
        CoreError::invalid(
            &format!("term {}", shown(text)),
            format!(
                "unknown name {name:?}{hint}; names are {}",
                known.join(", ")
            ),
        )
    }

    /// Check that every name `term` uses is known here (without evaluating it).
    pub fn check(&self, term: &Term) -> Result<()> {
        for name in term.names() {
            if !self.index.contains_key(&name) {
                return Err(self.unknown(&term.text, &name));
            }
        }
        Ok(())
    }
}

/// A basis described by terms: rows (the input channels), definitions of derived signals
/// (evaluated in order, each may use the previous ones), and named columns with one optional
/// term per row (no term: zero on that row).
#[derive(Debug, Clone, PartialEq)]
pub struct BasisSpec {
    /// Row (input channel) names.
    pub rows: Vec<String>,
    /// Derived signals `name = term`.
    pub definitions: Vec<(String, Term)>,
    /// Columns in θ order: name and one optional term per row.
    pub columns: Vec<(String, Vec<Option<Term>>)>,
}

impl BasisSpec {
    /// Every column has one term or none per row.
    pub(crate) fn check_columns(&self) -> Result<()> {
        let nu = self.rows.len();
        for (k, (name, terms)) in self.columns.iter().enumerate() {
            if terms.len() != nu {
                return Err(CoreError::shape(
                    &format!("column {k} ({name:?})"),
                    format!("one term or none per row ({nu} rows)"),
                    format!("{} entries", terms.len()),
                ));
            }
        }
        Ok(())
    }

    /// The names the columns use, directly or through definitions: the definitions among
    /// them are the ones to evaluate.
    pub(crate) fn needed(&self) -> HashSet<String> {
        let mut needed: HashSet<String> = self
            .columns
            .iter()
            .flat_map(|(_, terms)| terms.iter().flatten().flat_map(Term::names))
            .collect();
        for (name, term) in self.definitions.iter().rev() {
            if needed.contains(name) {
                needed.extend(term.names());
            }
        }
        needed
    }

    /// Evaluate the basis in `scope` (to which the definitions are added): the columns in
    /// lifted order, row-major `(nθ, nu, n)` (column `k`, row `r` at `[(k·nu + r)·n ..]`).
    pub fn evaluate(&self, scope: &mut Scope<'_>) -> Result<Vec<f64>> {
        let (nu, n) = (self.rows.len(), scope.n);
        self.check_columns()?;
        // only the definitions some column needs (directly or through another) are evaluated
        let needed = self.needed();
        for (name, term) in &self.definitions {
            scope.check(term)?;
            if needed.contains(name) {
                scope.define(name, term)?;
            } else {
                scope.push_signal(name, Signal::Skipped)?;
            }
        }
        let mut out = crate::budget::zeros("basis", &[self.columns.len(), nu, n])?;
        for (k, (name, terms)) in self.columns.iter().enumerate() {
            for (r, term) in terms.iter().enumerate() {
                if let Some(term) = term {
                    let what = format!(" of column {name:?}, row {:?}", self.rows[r]);
                    let v = term.evaluate(scope, &what)?;
                    out[(k * nu + r) * n..(k * nu + r + 1) * n].copy_from_slice(&v);
                }
            }
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scope() -> Scope<'static> {
        let (n, c) = (4, 2);
        // pos = t, vel = -1, acc = ch, jerk = 0, snap = 2
        let mut d = vec![0.0; 5 * n * c];
        for t in 0..n {
            for ch in 0..c {
                d[t * c + ch] = t as f64;
                d[(n + t) * c + ch] = -1.0;
                d[(2 * n + t) * c + ch] = ch as f64;
                d[(4 * n + t) * c + ch] = 2.0;
            }
        }
        let d: &'static [f64] = Box::leak(d.into_boxed_slice());
        let mut s = Scope::from_derivatives(d, n, &["x".into(), "y".into()]).unwrap();
        s.add_constant("g", 9.5).unwrap();
        s
    }

    fn eval(text: &str) -> Vec<f64> {
        Term::parse(text).unwrap().evaluate(&scope(), "").unwrap()
    }

    #[test]
    fn grammar_and_functions() {
        assert_eq!(eval("pos_x"), vec![0.0, 1.0, 2.0, 3.0]);
        assert_eq!(eval("1 + 2*pos_x^2"), vec![1.0, 3.0, 9.0, 19.0]);
        assert_eq!(eval("-pos_x**2"), vec![0.0, -1.0, -4.0, -9.0]);
        assert_eq!(eval("2^-1*snap_y"), vec![1.0; 4]);
        assert_eq!(eval("sign(pos_x - 1.5)"), vec![-1.0, -1.0, 1.0, 1.0]);
        assert_eq!(eval("sign(pos_x - 1)")[1], 0.0);
        assert_eq!(eval("abs(vel_x)*acc_y"), vec![1.0; 4]);
        assert_eq!(eval("g"), vec![9.5; 4]);
        assert_eq!(eval("(pos_x + 1)/2"), vec![0.5, 1.0, 1.5, 2.0]);
        assert_eq!(eval("1e-1*10"), vec![1.0; 4]);
        let v = eval("sin(pos_x)*cos(pos_x)");
        assert!((v[2] - 2f64.sin() * 2f64.cos()).abs() < 1e-16);
        assert_eq!(
            Term::parse("a*sign(b) + a").unwrap().names(),
            vec!["a", "b"]
        );
    }

    #[test]
    fn errors_say_what_and_where() {
        let e = Term::parse("acc_x*").unwrap_err().to_string();
        assert!(e.contains("at the end"), "{e}");
        let e = Term::parse("acc_x $ 2").unwrap_err().to_string();
        assert!(e.contains("'$' at position 6"), "{e}");
        let e = Term::parse("sgn(vel_x)").unwrap_err().to_string();
        assert!(e.contains("unknown function \"sgn\""), "{e}");
        let e = Term::parse("acc_x acc_y").unwrap_err().to_string();
        assert!(e.contains("expected an operator at position 6"), "{e}");
        let s = scope();
        let e = Term::parse("acc_q")
            .unwrap()
            .evaluate(&s, "")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("unknown name \"acc_q\"") && e.contains("did you mean"),
            "{e}"
        );
        let e = Term::parse("1/(pos_x - 2)")
            .unwrap()
            .evaluate(&s, " of column \"c\"");
        let e = e.unwrap_err().to_string();
        assert!(
            e.contains("of column \"c\" is not finite at sample 2"),
            "{e}"
        );
        let e = Term::parse("2^pos_x")
            .unwrap()
            .evaluate(&s, "")
            .unwrap_err()
            .to_string();
        assert!(e.contains("exponent"), "{e}");
        assert!(Term::parse("  ").is_err());
        assert!(Scope::new(2).add_signal("sign", vec![0.0; 2]).is_err());
        let e = Scope::new(2)
            .add_constant("pi", 3.0)
            .unwrap_err()
            .to_string();
        assert!(e.contains("\"pi\" is a built-in constant"), "{e}");
        assert_eq!(eval("2*pi"), vec![2.0 * std::f64::consts::PI; 4]);
    }

    #[test]
    fn long_and_deep_terms_are_refused_or_flat() {
        let deep = format!("{}1{}", "(".repeat(10_000), ")".repeat(10_000));
        let e = Term::parse(&deep).unwrap_err().to_string();
        assert!(
            e.contains("(20001 characters): longer than the 10000"),
            "{e}"
        );
        let deep = format!("{}1{}", "(".repeat(101), ")".repeat(101));
        let e = Term::parse(&deep).unwrap_err().to_string();
        assert!(e.contains("nested deeper than 100 levels"), "{e}");
        let calls = format!("{}pos_x{}", "abs(".repeat(101), ")".repeat(101));
        assert!(Term::parse(&calls).is_err());
        let ok = format!("{}pos_x{}", "abs(".repeat(100), ")".repeat(100));
        assert_eq!(eval(&ok), vec![0.0, 1.0, 2.0, 3.0]);
        // flat chains and runs of signs are not nested: no recursion per term or sign
        let sum = vec!["1"; 4_000].join("+");
        assert_eq!(eval(&sum), vec![4000.0; 4]);
        let prod = vec!["vel_x"; 1_500].join("*");
        assert_eq!(eval(&prod), vec![1.0; 4]);
        let signs = format!("{}pos_x", "-".repeat(9_001));
        assert_eq!(eval(&signs), vec![0.0, -1.0, -2.0, -3.0]);
        assert!(Term::parse(&"-".repeat(100_000)).is_err());
        let pow = format!("pos_x{}", "^1".repeat(101));
        assert!(Term::parse(&pow)
            .unwrap_err()
            .to_string()
            .contains("nested deeper"));
    }

    #[test]
    fn basis_spec_in_lifted_order() {
        let mut s = scope();
        let t = |x: &str| Some(Term::parse(x).unwrap());
        let spec = BasisSpec {
            rows: vec!["fx".into(), "fy".into()],
            definitions: vec![("twice".into(), Term::parse("2*pos_x").unwrap())],
            columns: vec![
                ("a".into(), vec![t("twice"), None]),
                ("b".into(), vec![t("1"), t("acc_y")]),
            ],
        };
        let out = spec.evaluate(&mut s).unwrap();
        assert_eq!(&out[..4], &[0.0, 2.0, 4.0, 6.0]);
        assert_eq!(&out[4..8], &[0.0; 4]);
        assert_eq!(&out[8..12], &[1.0; 4]);
        assert_eq!(&out[12..], &[1.0; 4]);
    }
}
