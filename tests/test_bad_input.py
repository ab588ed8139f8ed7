"""Bad input from an adversarial pass: each a clear error naming the culprit, nothing
changed, never a crash, a hang or a silent wrong answer."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from types import SimpleNamespace

import numpy as np
import pytest
from click.testing import CliRunner

import milc
from milc import _milc
from milc import reference as R
from milc.cli import main
from milc.io import TrialLogError, read_mapping, read_toml, read_trial

DEEP_TERMS = {
    "parentheses": "(" * 10_000 + "1" + ")" * 10_000,
    "abs": "abs(" * 10_000 + "1" + ")" * 10_000,
    "flat sum": "+".join(["1"] * 30_000),
    "minus signs": "-" * 100_000 + "1",
    "nested 101": "(" * 101 + "acc_x" + ")" * 101,
}


# -- the term parser: bounded length and depth, no recursion per term ---------------------
@pytest.mark.parametrize("term", DEEP_TERMS.values(), ids=DEEP_TERMS.keys())
def test_term_parser_refuses_long_and_deep_terms(term):
    with pytest.raises(ValueError, match="longer than the 10000 characters|nested deeper than 100"):
        _milc.check_terms([term], [])
    r = R.point_to_point(0.01, 0.05, 0.01, 100, 1000.0)
    with pytest.raises(ValueError, match="term "):
        milc.BasisBuilder(r).add("m", x=term)
    with pytest.raises(ValueError, match="term "):
        milc.BasisSpec(rows=("x",), columns=(("m", (("x", term),)),))


def test_long_flat_terms_within_the_limit_evaluate():
    r = R.point_to_point(0.01, 0.05, 0.01, 100, 1000.0)
    b = milc.BasisBuilder(r).add("m", x="+".join(["acc_x"] * 1500)).build()
    np.testing.assert_allclose(b.columns[:, 0, 0], 1500 * r.acc[:, 0], rtol=1e-12)


def test_campaign_init_refuses_a_deep_term(tmp_path):
    np.savez(tmp_path / "model.npz", markov=0.5 ** np.arange(1, 20)[None, None], fs=1e3, n=100)
    term = "(" * 10_000 + "acc_x" + ")" * 10_000
    (tmp_path / "basis.toml").write_text(f'[columns.m]\nx = "{term}"\n')
    args = ["campaign", "init", str(tmp_path / "s.milc"), "--model", str(tmp_path / "model.npz")]
    res = CliRunner().invoke(main, [*args, "--basis", str(tmp_path / "basis.toml")])
    assert res.exit_code == 2 and "longer than the 10000 characters" in res.output
    assert not (tmp_path / "s.milc").exists()


def test_pi_is_built_in_and_not_a_name_to_take():
    r = R.point_to_point(0.01, 0.05, 0.01, 100, 1000.0)
    b = milc.BasisBuilder(r).add("s", x="sin(2*pi*pos_x/0.01)").build()
    np.testing.assert_allclose(b.columns[:, 0, 0], np.sin(2 * np.pi * r.pos[:, 0] / 0.01))
    with pytest.raises(ValueError, match='"pi" is a built-in constant'):
        milc.BasisBuilder(r, constants={"pi": 3.0})
    with pytest.raises(ValueError, match='"pi" is a built-in constant'):
        milc.BasisSpec(rows=("x",), columns=(("m", (("x", "pi"),)),), constants=(("pi", 3.0),))


def test_basis_spec_from_dict_names_missing_and_misshapen_fields():
    cols = [{"name": "m", "terms": {"fx": "acc_x"}}]
    with pytest.raises(ValueError, match="basis: missing field 'columns'"):
        milc.BasisSpec.from_dict({"rows": ["fx"]})
    with pytest.raises(ValueError, match=r"basis.columns\[0\]: missing field 'terms'"):
        milc.BasisSpec.from_dict({"rows": ["fx"], "columns": [{"name": "m"}]})
    with pytest.raises(TypeError, match="basis.rows: expected a sequence of names, got 'fx'"):
        milc.BasisSpec.from_dict({"rows": "fx", "columns": cols})
    with pytest.raises(TypeError, match="basis.columns: expected a list"):
        milc.BasisSpec.from_dict({"rows": ["fx"], "columns": "m"})
    with pytest.raises(ValueError, match="basis: unknown fields"):
        milc.BasisSpec.from_dict({"rows": ["fx"], "columns": cols, "colums": []})


# -- TOML: one reader, bounded size and nesting --------------------------------------------
def test_params_from_toml_refuses_an_oversize_file_before_reading(tmp_path):
    big = tmp_path / "big.toml"
    with open(big, "wb") as fh:
        fh.truncate(200 * 1024 * 1024)  # sparse: 200 MB that take no disk
    code = textwrap.dedent(
        f"""
        import resource
        resource.setrlimit(resource.RLIMIT_AS, (1 << 30, 1 << 30))
        import milc
        try:
            milc.wirebonder.Params.from_toml({str(big)!r})
        except ValueError as exc:
            print(exc)
        """
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    limit = _milc.MAX_TOML_BYTES
    assert f"209715200 bytes, larger than the {limit} bytes a TOML file may have" in out.stdout


def test_params_from_toml_deep_nesting_is_an_error(tmp_path):
    p = tmp_path / "deep.toml"
    p.write_text("m1 = " + "[" * 100_000 + "]" * 100_000 + "\n")
    with pytest.raises(ValueError, match="recursion depth") as info:
        milc.wirebonder.Params.from_toml(p)
    assert len(str(info.value)) < 300  # not the whole line


@pytest.mark.parametrize("depth", [40, 5_000])
def test_deeply_nested_toml_is_a_clear_error_everywhere(tmp_path, depth):
    p = tmp_path / "deep.toml"
    p.write_text("a = " + "[" * depth + "]" * depth + "\n")
    with pytest.raises(TrialLogError, match="nested deeper than the 32 levels"):
        read_toml(p, "basis")
    with pytest.raises(TrialLogError, match="mapping .* nested deeper"):
        read_mapping(p)
    from milc.experiments import ConfigError, load_config

    with pytest.raises(ConfigError, match="config .* nested deeper"):
        load_config(p)
    np.savez(tmp_path / "model.npz", markov=0.5 ** np.arange(1, 20)[None, None], fs=1e3, n=100)
    args = ["campaign", "init", str(tmp_path / "s.milc"), "--model", str(tmp_path / "model.npz")]
    res = CliRunner().invoke(main, [*args, "--basis", str(p)])
    assert res.exit_code == 2 and "nested deeper" in res.output


def test_toml_reader_refuses_oversize_files(tmp_path):
    p = tmp_path / "big.toml"
    with open(p, "wb") as fh:
        fh.truncate(_milc.MAX_TOML_BYTES + 1)
    with pytest.raises(TrialLogError, match="larger than the .* bytes a TOML file may have"):
        read_toml(p, "config")
    with pytest.raises(TrialLogError, match="a directory"):
        read_toml(tmp_path, "config")


# -- iteration counts ------------------------------------------------------------------------
class CountingPlant:
    """A first-order loop that counts its trials and can misbehave."""

    def __init__(self, n, nan=False, channels=1):
        self.fs, self.ny, self.nu = 1000.0, 1, 1
        self.runs, self.nan, self.channels = 0, nan, channels

    def run(self, reference, f):
        self.runs += 1
        f = np.asarray(f)
        e = reference.pos[:, :1] - milc.BlockToeplitz(0.5 ** np.arange(1, 20), len(f)).apply(f)
        if self.nan:
            e[3, 0] = np.nan
        return SimpleNamespace(y=reference.pos[:, :1] - e, e=np.tile(e, (1, self.channels)))


def _probe(n=30):
    return R.Reference.from_samples(np.sin(np.linspace(0, 3, n))[:, None], 1000.0)


@pytest.mark.parametrize("bad", [10**9, 0, 2.0, True])
def test_model_free_step_bounds_its_iterations(bad):
    plant = CountingPlant(30)
    with pytest.raises((ValueError, TypeError), match="iterations"):
        milc.model_free_step(plant, _probe(), np.zeros((30, 1)), iterations=bad)
    assert plant.runs == 0


def test_every_iteration_count_is_bounded():
    J = milc.BlockToeplitz(0.5 ** np.arange(1, 20), 30)
    with pytest.raises(ValueError, match=r"maxiter: expected an integer in \[1, 10000\]"):
        milc.NormOptimalILC(J, maxiter=10**9)
    den = milc.Denominator({"a1": {"x": "vel"}}, rows=["x"], fs=1e3)
    with pytest.raises(ValueError, match="inner_iterations"):
        milc.RationalBasisILC(J, den, inner_iterations=10**6)
    learner = milc.BasisILC(J)
    with pytest.raises(ValueError, match="trials"):
        milc.run_trials(
            CountingPlant(30), learner, lambda r: None, lambda j: _probe(), trials=10**9
        )


def test_model_free_gradient_refuses_a_nan_or_misshapen_plant_error():
    n = 30
    r, f = _probe(n), np.zeros((n, 1))
    e = CountingPlant(n).run(r, f).e
    with pytest.raises(ValueError, match=r"plant.run\(...\).e is not finite at channel 0"):
        milc.model_free_gradient(CountingPlant(n, nan=True), r, f, e)
    with pytest.raises(ValueError, match=r"plant.run\(...\).e: expected shape \(31, 1\)"):
        milc.model_free_gradient(CountingPlant(n, channels=2), r, f, e)
    with pytest.raises(ValueError, match=r"plant.run\(...\).e"):
        milc.model_free_step(CountingPlant(n, nan=True), r, f, iterations=2)


# -- arguments: the rules of the one validation helper ----------------------------------
def test_real_arguments_are_not_bools():
    with pytest.raises(TypeError, match="fs: expected a real number, got bool"):
        milc.Limits(rate=1.0, fs=True)
    with pytest.raises(TypeError, match="amplitude: expected real numbers, got bool"):
        milc.Limits(amplitude=True).steps(1)


def test_model_trial_length_must_be_an_integer(tmp_path):
    from milc._campaign_cli import read_model

    np.savez(tmp_path / "m.npz", markov=0.5 ** np.arange(1, 20)[None, None], fs=1e3, n=300.7)
    with pytest.raises(TypeError, match="n: expected an integer, got float"):
        read_model(str(tmp_path / "m.npz"))


@pytest.mark.parametrize("kind", ["amplitude", "rate", "error"])
def test_constrained_limit_below_float64_resolution_names_it(kind):
    r = R.point_to_point(0.01, 0.05, 0.01, 100, 1000.0)
    b = milc.BasisBuilder(r).add("m", x="acc_x").add("kv", x="vel_x").build()
    J = milc.BlockToeplitz(0.5 ** np.arange(1, 40), 100)
    e = J.apply(b.feedforward([2.0, 0.1]))
    lim = milc.Limits(**{kind: 1e-300}, **({"fs": 1e3} if kind == "rate" else {}))
    with pytest.raises(ValueError, match=f"{kind}: the limit .* at channel 0 is below 1e-100"):
        milc.ConstrainedBasisILC(J, Wf=1e-12, limits=lim).update(np.zeros(2), e, b)
    with pytest.raises(ValueError, match=f"{kind}: the limit"):
        milc.ConstrainedNormOptimalILC(J, Wf=1e-12, limits=lim).update(np.zeros((100, 1)), e)


# -- trial logs ------------------------------------------------------------------------------
def test_csv_numbers_are_plain_decimals(tmp_path):
    p = tmp_path / "log.csv"
    p.write_text("t,r_x,y_x\n0,0,0\n0.001,1_000,0\n")
    with pytest.raises(TrialLogError, match=r"column 'r_x', sample 1: '1_000' is not a number"):
        read_trial(p)


def test_hdf5_character_arrays_are_text_not_numbers(tmp_path):
    h5py = pytest.importorskip("h5py")
    p = tmp_path / "log.mat"
    n = 5
    with h5py.File(p, "w") as h:
        h["t"] = np.arange(n) / 1e3
        h["y_x"] = np.zeros(n)
        d = h.create_dataset("r_x", data=np.array([ord(c) for c in "hello"], dtype=np.uint16))
        d.attrs["MATLAB_class"] = np.bytes_("char")
    with pytest.raises(TrialLogError, match="column 'r_x': expected numbers, got dtype <U5"):
        read_trial(p, format="hdf5")
