"""The generated real-time code (milc.export) compiled and run against milc's own evaluation:
C99 with the system compiler, Rust with rustc (as a no_std library, and as modules of a std
harness, both warning-free). Each language is built once for the module (every case in one
harness); a case's θ is an input of the harness, so one build runs several θ.

Agreement is per sample and row: |f_code − f_milc| <= 1e-12 · Σ_k |θ_k ψ_k(t)| (the size of
the terms the sample sums; equal to |f| when they do not cancel); for a rational basis the
same bound on the filtered output, scaled by max_t |f_milc| of the row.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import milc
from milc import reference as R
from milc import wirebonder as W
from milc._rational import _row_inverse

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))

CC = shutil.which("cc")
RUSTC = shutil.which("rustc")
C_FLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2"]
RUST_FLAGS = ["--edition", "2021", "-O", "-D", "warnings"]
RTOL = 1e-12


def every_term_spec() -> milc.BasisSpec:
    """A spec using every kind of term: products, quotients, integral, negative, large and
    fractional powers (numeric and constant exponents), sign (with exact zeros at rest), abs,
    tanh, sin, cos, exp, sqrt, unary minus, literals, constants, constant and chained signal
    definitions, an unused definition (NaN if it were evaluated), a constant column, a row
    without terms."""
    cols = {
        "prod": {"u": "acc_a*vel_b*ga"},
        "powers": {"u": "vel_a^3 + (1 + pos_b^2)^-2 + abs(jerk_a)^1.5", "v": "(1+vel_a^2)**64"},
        "const_exp": {"v": "pos_a^(k - 0.5) + abs(pos_a)^(1/3)"},
        "sgn": {"v": "sign(vel_a)", "u": "sign(vel_b - 0.0)*acc_a"},
        "abs_tanh": {"u": "tanh(vel_a/0.01)", "v": "abs(acc_b)"},
        "trig": {"v": "sin(pos_a) - cos(2*pos_b)"},
        "exp_sqrt": {"u": "exp(-abs(pos_a)) * sqrt(1 + snap_b^2)"},
        "constant": {"u": "s2", "v": "c0*k"},
        "neg_div": {"u": "-(-jerk_b) + acc_a/(1 + abs(ga))", "v": "-gb"},
        "literals": {"v": "1e-3*snap_a + .5*vel_b - 2.5E+1*jerk_a"},
    }
    return milc.BasisSpec(
        rows=("u", "v", "idle"),
        columns=tuple((k, tuple(v.items())) for k, v in cols.items()),
        definitions=(
            ("s2", "2*k"),
            ("ga", "pos_a/k - c0"),
            ("gb", "sin(ga)*cos(vel_b)"),
            ("unused", "sqrt(pos_a - 1e3)"),
        ),  # fmt: skip
        constants=(("k", 2.5), ("c0", -0.75)),
        shift=0.25,
        channels=("a", "b"),
    )


def every_term_refs() -> list[R.Reference]:
    n, fs = 800, 1e3
    return [
        R.point_to_point([0.3, -0.2], [0.3, 0.25], [0.1, 0.2], n, fs, names=["a", "b"]),
        R.point_to_point(
            [-0.5, 0.4],
            [0.4, 0.2],
            [0.05, 0.3],
            n,
            fs,
            [0.1, -0.2],
            profile="snap",
            names=["a", "b"],
        ),  # fmt: skip
    ]


def random_term(rng: np.random.Generator, depth: int) -> str:
    """A random expression of the term language; parentheses only sometimes, so precedence
    and associativity are exercised (any string that parses is a valid case)."""
    leaves = ["pos_a", "vel_a", "acc_b", "jerk_a", "snap_b", "ga", "k", "c0", "2.5", "0.5e-1"]
    if depth == 0 or rng.random() < 0.25:
        return str(rng.choice(leaves))

    def sub() -> str:
        t = random_term(rng, depth - 1)
        return f"({t})" if rng.random() < 0.5 else t

    kind = int(rng.integers(7))
    if kind == 0:
        return f"{sub()} {rng.choice(['+', '-', '*'])} {sub()}"
    if kind == 1:
        return f"{sub()}/(1 + abs({random_term(rng, depth - 1)}))"
    if kind == 2:
        return f"-{sub()}"
    if kind == 3:
        fn = rng.choice(["sin", "cos", "tanh", "abs", "sign"])
        return f"{fn}({random_term(rng, depth - 1)})"
    if kind == 4:
        return f"sqrt(1 + ({random_term(rng, depth - 1)})^2) * exp(tanh({sub()}))"
    if kind == 5:
        return f"{sub()}{rng.choice(['^', '**'])}{rng.choice(['2', '3', '-1', '(k-0.5)'])}"
    return f"abs({random_term(rng, depth - 1)})^{rng.choice(['0.5', '1.7', '(1/3)'])}"


def random_spec(count: int = 30) -> milc.BasisSpec:
    """``count`` random terms milc evaluates to finite values on the every-term references,
    one column each on a random row."""
    base = every_term_spec()
    rng = np.random.default_rng(11)
    refs = every_term_refs()
    cols: list[tuple[str, tuple[tuple[str, str], ...]]] = []
    while len(cols) < count:
        term = random_term(rng, 4)
        row = str(rng.choice(["u", "v"]))
        one = milc.BasisSpec(rows=("u", "v"), columns=(("t", ((row, term),)),),
                             definitions=base.definitions[:3], constants=base.constants,
                             shift=base.shift, channels=base.channels)  # fmt: skip
        try:
            for ref in refs:
                one.evaluate(ref)
        except ValueError:  # not finite on these references (1/0, an overflow)
            continue
        cols.append((f"t{len(cols)}", ((row, term),)))
    return milc.BasisSpec(
        rows=("u", "v"),
        columns=tuple(cols),
        definitions=base.definitions,
        constants=base.constants,
        shift=base.shift,
        channels=base.channels,
    )


def psi3_case() -> tuple[milc.BasisSpec, np.ndarray, list[R.Reference]]:
    wb = W.WireBonder(fidelity="realistic")
    spec = W.basis_spec("psi3", shift=0.5 + wb.delay)
    theta = np.asarray(wb.true_theta("psi3"), dtype=float)
    theta[theta == 0] = [3.0, 2.0, 1e-3, 0.02, 0.1, 0.3][: int(np.sum(theta == 0))]
    z0 = wb.equilibrium_z()
    refs = [
        W.paper_task(wb, 1500),
        R.point_to_point([-5e-3, 1e-3, 3e-3], [0.02, 0.04, 0.02], [0.01, 0.02, 0.03], 1500,
                         wb.fs, initial=[1e-3, -2e-3, z0], profile="snap"),
    ]  # fmt: skip
    return spec, theta, refs


def gantry_case() -> tuple[milc.BasisSpec, np.ndarray, list[R.Reference]]:
    import gantry

    refs = [
        gantry.setpoint(1200, [0.05, 0.03], [0.15, 0.12], [0.05, 0.08]),
        gantry.setpoint(1200, [0.04, -0.036], [0.13, 0.13], [0.05, 0.08]),
    ]
    spec = gantry.basis_builder(refs[0]).spec()
    theta = np.array([5.0, 15.0, 2.5e-6, 4.0, 10.0, 3.0, 0.2])
    return spec, theta, refs


def den4(roots: list[float]) -> tuple[milc.Denominator, np.ndarray]:
    """A denominator with every derivative (vel … snap) and θ_a placing its four poles at
    ``roots``: q²a(q) = c·Π(q − z_i), scaled to a(1) = 1."""
    fs = 1e3
    den = milc.Denominator({f"a_{o}": {"x": o} for o in ("vel", "acc", "jerk", "snap")},
                           rows=["x"], fs=fs)  # fmt: skip
    poly = np.real(np.poly(roots))
    alpha = (poly / poly.sum())[::-1]  # lags −2 … 2
    st = den._stencil[:, 0, :].T  # (5 lags, 4 θ_a)
    theta_a = np.linalg.lstsq(st, alpha - den._base[0], rcond=None)[0]
    np.testing.assert_allclose(den.coefficients(theta_a)[0], alpha, atol=1e-9 * np.abs(alpha).max())
    return den, theta_a


def rational_cases() -> dict[str, tuple]:
    axis = milc.plants.two_mass_axis()
    n = 800
    refs = [R.point_to_point(0.01, 0.06, 0.05, n, axis.fs),
            R.point_to_point(-0.02, 0.05, 0.1, n, axis.fs, profile="snap")]  # fmt: skip
    b = milc.BasisBuilder(refs[0], shift=0.5)
    for name, term in milc.plants.NUMERATOR:
        b.add(name, x=term)
    two_mass = (b.spec(), axis.denominator(), np.asarray(axis.rational_theta), refs)
    den, theta_a = den4([0.5, -0.3, 0.8, 0.2])
    spec = milc.BasisSpec(rows=("x",), columns=(("b1", (("x", "acc_x"),)),
                          ("b2", (("x", "snap_x*1e-4 + vel_x"),))), channels=("x",))  # fmt: skip
    order4 = (
        spec,
        den,
        np.concatenate([[2.0, 0.5], theta_a]),
        [
            R.point_to_point(0.2, 0.3, 0.05, 600, 1e3),
            R.point_to_point(-0.1, 0.2, 0.2, 600, 1e3, profile="snap"),
        ],
    )
    return {"two_mass": two_mass, "order4": order4}


def cases() -> dict[str, tuple]:
    """name → (spec, denominator or None, θ, references)."""
    spec, theta, refs = psi3_case()
    out = {"psi3": (spec, None, theta, refs)}
    spec, theta, refs = gantry_case()
    out["gantry"] = (spec, None, theta, refs)
    spec = every_term_spec()
    rng = np.random.default_rng(4)
    out["every"] = (spec, None, rng.uniform(0.5, 2.0, spec.ntheta) * rng.choice([-1, 1],
                    spec.ntheta), every_term_refs())  # fmt: skip
    spec = random_spec()
    out["random"] = (spec, None, rng.uniform(-2.0, 2.0, spec.ntheta), every_term_refs())
    out.update(rational_cases())
    return out


C_CASE = """
static void run_{p}(const double *buf, long n, double *out)
{{
    const double *theta = buf;
    const double (*r)[{P}_NCH][{P}_NDER] = (const double (*)[{P}_NCH][{P}_NDER])(buf + {P}_NTHETA);
    long t;
    {state}
    for (t = 0; t < n; ++t) {{
        {p}_feedforward(r[t], theta, {arg}out + 1 + t * {P}_NU);
    }}
}}
"""

C_MAIN = """
int main(int argc, char **argv)
{{
    FILE *fh;
    long size, n;
    double *buf, *out = NULL;
    if (argc != 4 || (fh = fopen(argv[2], "rb")) == NULL) {{
        return 2;
    }}
    fseek(fh, 0, SEEK_END);
    size = ftell(fh) / (long)sizeof(double);
    fseek(fh, 0, SEEK_SET);
    buf = malloc((size_t)size * sizeof(double));
    if (buf == NULL || fread(buf, sizeof(double), (size_t)size, fh) != (size_t)size) {{
        return 2;
    }}
    fclose(fh);
    n = (long)buf[0];
{dispatch}
    if (out == NULL) {{
        return 3;
    }}
    fh = fopen(argv[3], "wb");
    fwrite(out, sizeof(double), (size_t)(1 + n * nu), fh);
    fclose(fh);
    return 0;
}}
"""

RUST_CASE = """
fn run_{p}(buf: &[f64], n: usize) -> Vec<f64> {{
    use {p} as m;
    let theta: [f64; m::NTHETA] = buf[..m::NTHETA].try_into().unwrap();
    let mut out = vec![0.0; 1 + n * m::NU];
    {state}
    for t in 0..n {{
        let at = m::NTHETA + t * m::NCH * m::NDER;
        let mut r = [[0.0; m::NDER]; m::NCH];
        for (c, rc) in r.iter_mut().enumerate() {{
            rc.copy_from_slice(&buf[at + c * m::NDER..at + (c + 1) * m::NDER]);
        }}
        let mut f = [0.0; m::NU];
        m::feedforward(&r, &theta, {arg}&mut f);
        out[1 + t * m::NU..1 + (t + 1) * m::NU].copy_from_slice(&f);
    }}
    out
}}
"""

RUST_MAIN = """
fn main() {{
    let args: Vec<String> = std::env::args().collect();
    let raw = std::fs::read(&args[2]).unwrap();
    let buf: Vec<f64> = raw
        .chunks_exact(8)
        .map(|b| f64::from_le_bytes(b.try_into().unwrap()))
        .collect();
    let n = buf[0] as usize;
    let out = match args[1].as_str() {{
{dispatch}
        other => panic!("unknown case {{other}}"),
    }};
    let bytes: Vec<u8> = out.iter().flat_map(|v| v.to_le_bytes()).collect();
    std::fs::write(&args[3], bytes).unwrap();
}}
"""


def c_harness(names: dict[str, bool]) -> str:
    src = "#include <stdio.h>\n#include <stdlib.h>\n#include <string.h>\n"
    src += "".join(f'#include "{p}.h"\n' for p in names)
    for p, rational in names.items():
        state = (f"{p}_state s;\n    out[0] = {p}_reset(&s, theta);" if rational
                 else "out[0] = 0.0;")  # fmt: skip
        src += C_CASE.format(p=p, P=p.upper(), state=state, arg="&s, " if rational else "")
    dispatch = "    int nu = 0;\n" + "".join(
        f'    if (strcmp(argv[1], "{p}") == 0) {{\n        nu = {p.upper()}_NU;\n'
        f"        out = calloc((size_t)(1 + n * nu), sizeof(double));\n"
        f"        run_{p}(buf + 1, n, out);\n    }}\n"
        for p in names
    )
    return src + C_MAIN.format(dispatch=dispatch)


def rust_harness(names: dict[str, bool]) -> str:
    src = "".join(f"mod {p};\n" for p in names)
    for p, rational in names.items():
        state = ("let mut s = m::State::new();\n    out[0] = match m::reset(&mut s, &theta) {\n"
                 "        Ok(()) => 0.0,\n        Err(u) => (u + 1) as f64,\n    };"
                 if rational else "")  # fmt: skip
        src += RUST_CASE.format(p=p, state=state, arg="&mut s, " if rational else "")
    dispatch = "".join(f'        "{p}" => run_{p}(&buf[1..], n),\n' for p in names)
    return src + RUST_MAIN.format(dispatch=dispatch)


def run(cmd: list[str], cwd: Path) -> None:
    res = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, check=False)
    assert res.returncode == 0, f"{' '.join(cmd)}\n{res.stdout}\n{res.stderr}"


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """Every case exported in C and Rust and compiled into one harness per language."""
    root = tmp_path_factory.mktemp("export")
    cs = cases()
    kinds = {p: den is not None for p, (_, den, _, _) in cs.items()}
    binaries = {}
    for lang in ("c", "rust"):
        d = root / lang
        for p, (spec, den, theta, _) in cs.items():
            milc.export(spec, theta, lang, d, p, denominator=den)
    if CC is not None:
        d = root / "c"
        (d / "main.c").write_text(c_harness(kinds))
        for p in kinds:
            run([CC, *C_FLAGS, "-c", f"{p}.c", "-o", f"{p}.o"], d)
        run([CC, "-std=c99", "-O2", "-o", "harness", "main.c", *(f"{p}.o" for p in kinds),
             "-lm"], d)  # fmt: skip
        binaries["c"] = d / "harness"
    if RUSTC is not None:
        d = root / "rust"
        lib = "#![no_std]\n" + "".join(f"pub mod {p};\n" for p in kinds)
        (d / "lib.rs").write_text(lib)
        run([RUSTC, *RUST_FLAGS, "--crate-type", "rlib", "--crate-name", "exported", "lib.rs"], d)
        (d / "main.rs").write_text(rust_harness(kinds))  # the modules in a std binary
        run([RUSTC, *RUST_FLAGS, "main.rs", "-o", "harness"], d)
        binaries["rust"] = d / "harness"
    return {"root": root, "cases": cs, "binaries": binaries}


def run_code(built, lang: str, case: str, theta, reference) -> tuple[float, np.ndarray]:
    """The generated code of ``case`` on ``reference``: (reset status, f (n, nu))."""
    if lang not in built["binaries"]:
        pytest.skip(f"no {'C compiler (cc)' if lang == 'c' else 'rustc'} on this machine")
    spec = built["cases"][case][0]
    r = reference.shifted(spec.shift).stacked()  # (5, n, c): the caller's preview
    n = r.shape[1]
    buf = np.concatenate([[n], np.asarray(theta, dtype=float), r.transpose(1, 2, 0).ravel()])
    d = built["root"] / lang
    inp, outp = d / f"{case}.in", d / f"{case}.out"
    buf.astype("<f8").tofile(inp)
    res = subprocess.run([str(built["binaries"][lang]), case, str(inp), str(outp)],
                         capture_output=True, text=True, check=False)  # fmt: skip
    assert res.returncode == 0, res.stderr
    out = np.fromfile(outp, dtype="<f8")
    return float(out[0]), out[1:].reshape(n, len(spec.rows))


def assert_matches(f, ref, scale):
    err = np.abs(f - ref)
    bad = err > RTOL * scale
    assert not np.any(bad), (
        f"{int(bad.sum())} samples off; worst {np.max(err / np.maximum(scale, 1e-300)):.3g} "
        "relative"
    )


LANGS = ["c", "rust"]
POLY = ["psi3", "gantry", "every", "random"]


@pytest.mark.parametrize("lang", LANGS)
@pytest.mark.parametrize("case", POLY)
def test_generated_code_equals_milc_per_sample(built, lang, case):
    spec, _, theta, refs = built["cases"][case]
    rng = np.random.default_rng(7)
    thetas = [theta, theta * rng.uniform(0.5, 1.5, theta.shape)]  # the default and another
    for ref in refs:
        psi = spec.evaluate(ref).columns  # (n, nu, nθ)
        assert np.all(np.any(psi != 0, axis=0).any(axis=0))  # every column is exercised
        for th in thetas:
            _, f = run_code(built, lang, case, th, ref)
            assert_matches(f, psi @ th, np.abs(psi * th).sum(axis=2))


def test_sign_is_zero_at_rest_in_the_generated_code(built):
    spec, _, theta, refs = built["cases"]["every"]
    ref = refs[0]
    k = spec.names.index("sgn")
    onehot = np.zeros_like(theta)
    onehot[k] = 1.0
    for lang in LANGS:
        _, f = run_code(built, lang, "every", onehot, ref)
        at_rest = ref.shifted(spec.shift).vel[:, 0] == 0
        assert at_rest.sum() > 50 and np.all(f[at_rest, 1] == 0.0)
        assert set(np.unique(f[:, 1])) == {0.0, 1.0}  # a move forwards, at rest around it


@pytest.mark.parametrize("lang", LANGS)
@pytest.mark.parametrize("case", ["two_mass", "order4"])
def test_rational_code_equals_milcs_filter(built, lang, case):
    spec, den, theta, refs = built["cases"][case]
    nb = spec.ntheta
    J = milc.BlockToeplitz(np.ones((1, 1, 1)), refs[0].n)
    learner = milc.RationalBasisILC(J, den)
    for ref in refs:
        basis = spec.evaluate(ref)
        want = learner.feedforward(theta, basis)
        status, f = run_code(built, lang, case, theta, ref)
        assert status == 0
        assert_matches(f, want, np.max(np.abs(want), axis=0))
    # θ_a = 0: A = 1, f = Ψθ_b
    th0 = np.concatenate([theta[:nb], np.zeros(theta.size - nb)])
    status, f = run_code(built, lang, case, th0, refs[0])
    psi = spec.evaluate(refs[0]).columns
    assert status == 0
    assert_matches(f, psi @ th0[:nb], np.abs(psi * th0[:nb]).sum(axis=2))


@pytest.mark.parametrize("lang", LANGS)
def test_rational_reset_refuses_what_milc_cannot_run_causally(built, lang):
    spec, den, theta, refs = built["cases"]["order4"]
    nb = spec.ntheta
    verdicts = [([0.5, -0.3, 0.8, 0.2], True), ([0.5, -0.3, 1.2, 0.2], False),
                ([0.7, 0.75, -0.9, 0.0], True), ([0.5, 0.5, 0.5, -1.05], False)]  # fmt: skip
    for roots, causal in verdicts:
        _, theta_a = den4(roots)
        inv = _row_inverse(den.coefficients(theta_a)[0])
        assert (inv.anticausal.size == 1 and inv.shift <= 0) == causal  # milc's own verdict
        th = np.concatenate([theta[:nb], theta_a])
        status, f = run_code(built, lang, "order4", th, refs[0])
        assert status == (0 if causal else 1)
        if not causal:
            assert np.all(f == 0)  # no feedforward until a good reset


def test_generated_c_allocates_nothing_and_writes_no_globals(built):
    """Every object the generated C defines is read-only (.rodata, or .data.rel.ro for
    pointers the loader relocates), and it calls nothing but the math library."""
    if "c" not in built["binaries"]:
        pytest.skip("no C compiler (cc) on this machine")
    objdump = shutil.which("objdump")
    if objdump is None:
        pytest.skip("no objdump on this machine")
    libm = {"sin", "cos", "sincos", "tanh", "exp", "sqrt", "pow", "fabs"}  # sincos: GCC fuses
    for p in built["cases"]:
        obj = built["root"] / "c" / f"{p}.o"
        table = subprocess.run([objdump, "-t", str(obj)], capture_output=True, text=True,
                               check=True).stdout  # fmt: skip
        rows = [ln.split() for ln in table.splitlines() if "\t" in ln or " O " in ln]
        objects = [(r[-3], r[-1]) for r in rows if len(r) >= 5 and "O" in r[1:-3]]
        undefined = {r[-1] for r in rows if len(r) >= 4 and r[-3] == "*UND*"}
        writable = [(sec, s) for sec, s in objects
                    if not sec.startswith((".rodata", ".data.rel.ro"))]  # fmt: skip
        assert objects and not writable, (p, writable)
        assert undefined <= libm, (p, undefined - libm)


def test_header_carries_spec_names_units_version_and_hash(tmp_path):
    spec, theta, _ = psi3_case()
    units = {"m1+m2+m3": "kg", "kvx": "N·s/m"}
    path = tmp_path / "theta.json"
    milc.Theta(theta, spec.names).to_json(path, spec, units=units)
    (h, _), (rs,) = (milc.export(spec, path, "c", tmp_path, "wb"),
                     milc.export(spec, path, "rust", tmp_path, "wb"))  # fmt: skip
    head, rust = h.read_text(), rs.read_text()
    digest = milc.spec_hash(spec)
    assert f'#define WB_SPEC_HASH "{digest}"' in head and f'SPEC_HASH: &str = "{digest}"' in rust
    assert f"milc {milc.__version__}" in head and f"milc {milc.__version__}" in rust
    assert "[0] m1+m2+m3 [kg] = 2.25: fx: acc_x" in head and "p = acc_gamma*sin_gamma" in head
    assert '"N\\302\\267s/m"' in (tmp_path / "wb.c").read_text()  # UTF-8 as octal escapes
    assert '"N·s/m"' in rust and "#define WB_SHIFT" in head and "pub const SHIFT: f64" in rust
    assert json.loads(path.read_text())["spec_hash"] == digest


def test_bad_specs_are_errors_before_any_file_is_written(tmp_path):
    def spec(term: str, **kw) -> milc.BasisSpec:
        return milc.BasisSpec(rows=("x",), columns=(("a", (("x", term),)),), channels=("x",),
                              **kw)  # fmt: skip

    out = tmp_path / "gen"
    # terms that do not parse are refused by the spec itself, before export is reached
    for term, want in [("sgn(vel_x)", 'unknown function "sgn"'), ("2*", "at the end")]:
        with pytest.raises(ValueError, match=want):
            spec("acc_x", definitions=(("d", term),))
    cases = [
        (spec("acc_x*wind"), 'unknown name "wind"'),  # a named signal exists only in Python
        (spec("vel_x^pos_x"), "an exponent must be a number or a constant, not a signal"),
        (spec("acc_x*1e400"), "is not finite"),
    ]
    for s, want in cases:
        for lang in LANGS:
            with pytest.raises(ValueError) as exc:
                milc.export(s, [1.0], lang, out)
            assert want in str(exc.value), str(exc.value)
    with pytest.raises(ValueError, match="channels are not set"):
        milc.export(milc.BasisSpec(rows=("x",), columns=(("a", (("x", "acc_x"),)),)), [1.0],
                    "c", out)  # fmt: skip
    with pytest.raises(ValueError, match=r'lang: expected one of \["c", "rust"\]'):
        milc.export(spec("acc_x"), [1.0], "fortran", out)
    with pytest.raises(ValueError, match="prefix"):
        milc.export(spec("acc_x"), [1.0], "c", out, prefix="my-ff")
    with pytest.raises(ValueError, match="missing"):
        milc.export(spec("acc_x"), {"b": 1.0}, "c", out)
    # a rational basis whose inverse is not causal and stable at θ
    den, theta_a = den4([0.5, -0.3, 1.2, 0.2])
    s = milc.BasisSpec(rows=("x",), columns=(("b", (("x", "acc_x"),)),), channels=("x",))
    with pytest.raises(ValueError, match=r"row \"x\".*outside the unit circle"):
        milc.export(s, np.concatenate([[1.0], theta_a]), "c", out, denominator=den)
    acc_only = milc.Denominator({"a2": {"x": "acc"}}, rows=["x"], fs=1e3)  # symmetric: never
    with pytest.raises(ValueError, match="non-causal"):
        milc.export(s, [1.0, 1e-5], "rust", out, denominator=acc_only)
    assert not out.exists()


def test_theta_file_round_trips_and_guards_its_spec(tmp_path):
    spec, theta, _ = psi3_case()
    path = tmp_path / "theta.json"
    th = milc.Theta(theta, spec.names)
    th.to_json(path, spec, units={"I": "kg·m²"})
    assert milc.Theta.from_json(path) == th and milc.Theta.from_json(path, spec) == th
    body = json.loads(path.read_text())
    assert body["units"] == {"I": "kg·m²"} and body["format"] == "milc-theta"
    other = W.basis_spec("psi3", shift=0.0)
    with pytest.raises(ValueError, match="written for the spec with hash"):
        milc.Theta.from_json(path, other)
    with pytest.raises(ValueError, match="written for the spec with hash"):
        milc.export(other, path, "c", tmp_path / "never")
    assert not (tmp_path / "never").exists()
    body["values"][0] += 1.0
    path.write_text(json.dumps(body))
    with pytest.raises(ValueError, match="SHA-256 does not match"):
        milc.Theta.from_json(path)
    del body["sha256"]  # a hand-written file: no checksum, still read
    path.write_text(json.dumps(body))
    assert milc.Theta.from_json(path)[spec.names[0]] == theta[0] + 1.0
    body["version"] = 2
    path.write_text(json.dumps(body))
    with pytest.raises(ValueError, match="newer than this milc reads"):
        milc.Theta.from_json(path)
    path.write_text("{")
    with pytest.raises(ValueError, match="not JSON"):
        milc.Theta.from_json(path)
    with pytest.raises(ValueError, match=r"units: no parameter 'mass'"):
        th.to_json(path, spec, units={"mass": "kg"})


def test_cli_export_from_a_basis_file_and_a_theta_file(tmp_path):
    from click.testing import CliRunner

    from milc.cli import main

    (tmp_path / "basis.toml").write_text('preset = "psi3"\nshift = 0.75\n')
    spec = W.basis_spec("psi3", shift=0.75)
    theta = milc.Theta(np.arange(1.0, 13.0), spec.names)
    theta.to_json(tmp_path / "theta.json", spec)
    runner = CliRunner()
    args = ["export", "--basis", str(tmp_path / "basis.toml"), "--out", str(tmp_path / "gen")]
    res = runner.invoke(main, [*args, "--theta", str(tmp_path / "theta.json"), "--lang", "rust"])
    assert res.exit_code == 0, res.output
    rs = (tmp_path / "gen" / "milc.rs").read_text()
    assert "THETA_DEFAULT: [f64; NTHETA] = [1.0, 2.0," in rs and milc.spec_hash(spec) in rs
    res = runner.invoke(main, [*args, "--prefix", "zeros"])  # no θ file: zeros
    assert res.exit_code == 0, res.output
    assert "= {\n    0.0,\n    0.0," in (tmp_path / "gen" / "zeros.c").read_text()
    # a θ file of another basis, a bad prefix: exit 2, nothing written
    (tmp_path / "other.toml").write_text('preset = "psi3"\nshift = 0.5\n')
    bad = ["export", "--basis", str(tmp_path / "other.toml"), "--out", str(tmp_path / "never")]
    res = runner.invoke(main, [*bad, "--theta", str(tmp_path / "theta.json")])
    assert res.exit_code == 2 and "written for the spec with hash" in res.output
    res = runner.invoke(main, [*bad, "--prefix", "no-dash"])
    assert res.exit_code == 2 and "prefix" in res.output
    assert not (tmp_path / "never").exists()


def test_cli_export_of_a_rational_basis_file(tmp_path):
    from click.testing import CliRunner

    from milc.cli import main

    axis = milc.plants.two_mass_axis()
    text = """rows = ["x"]
channels = ["x"]
shift = 0.5
[columns]
b1 = {x = "vel_x"}
b2 = {x = "acc_x"}
b3 = {x = "jerk_x"}
b4 = {x = "snap_x"}
[denominator]
fs = 2000.0
columns = {a1 = {x = "vel"}, a2 = {x = "acc"}}
"""
    (tmp_path / "basis.toml").write_text(text)
    spec, den = milc._export.read_basis_file(tmp_path / "basis.toml")
    assert den == axis.denominator() and spec.names == ("b1", "b2", "b3", "b4")
    axis.rational_theta.to_json(tmp_path / "theta.json", spec, denominator=den)
    args = ["--basis", str(tmp_path / "basis.toml"), "--theta", str(tmp_path / "theta.json")]
    res = CliRunner().invoke(main, ["export", *args, "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    assert (
        "int milc_reset(milc_state *state, const double *theta);"
        in (tmp_path / "milc.h").read_text()
    )
