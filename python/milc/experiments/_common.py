"""Shared machinery of the experiments: plants, references, normalised weights, runs,
figures, data files and verdicts."""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from .. import BasisILC, BlockToeplitz, NormOptimalILC, TrialHistory, run_trials
from .. import reference as R
from ..wirebonder import (
    PaperScales,
    PaperWeights,
    Params,
    WireBonder,
    basis,
    paper_scales,
    paper_task,
    paper_weights,
)
from ._config import Config

AXES = ("x", "y", "z")


@dataclass(frozen=True)
class Verdict:
    """One claim of the paper, checked on our data: ``reproduced`` and the measured numbers.

    Parameters
    ----------
    experiment : str
        The experiment's name.
    claim : str
        The paper's claim, in words.
    reproduced : bool
        Whether our data show it.
    measured : str
        The measured numbers (and, when not reproduced, the likely reason).

    Examples
    --------
    >>> from milc.experiments import Verdict
    >>> v = Verdict("b1", "the error falls below 1 µm", True, "0.04 µm")
    >>> v.reproduced, v.measured
    (True, '0.04 µm')
    """

    experiment: str
    claim: str
    reproduced: bool
    measured: str


@dataclass
class Result:
    """What one experiment produced (paths relative to the output directory).

    Parameters
    ----------
    name, title : str
        The experiment's name and title.
    figures, tables : list of (str, str)
        (path, caption) of each figure and table.
    verdicts : list of Verdict
        The claims checked.
    data : list of str
        Paths of the data files written.
    notes : list of str
        Remarks for the report.
    seconds : float
        The experiment's run time.

    Examples
    --------
    >>> from milc.experiments import Result
    >>> res = Result("b1", "Basis ILC on the rigid machine")
    >>> res.verdict("the error falls below 1 µm", True, "0.04 µm")
    >>> [v.reproduced for v in res.verdicts]
    [True]
    """

    name: str
    title: str
    figures: list[tuple[str, str]] = field(default_factory=list)
    tables: list[tuple[str, str]] = field(default_factory=list)
    verdicts: list[Verdict] = field(default_factory=list)
    data: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    seconds: float = 0.0

    def verdict(self, claim: str, ok: Any, measured: str, why: str = "") -> None:
        """Record a verdict; ``why`` (the likely reason) is appended when not reproduced.

        Parameters
        ----------
        claim : str
            The paper's claim.
        ok : object
            Whether it is reproduced (its truth value).
        measured : str
            The measured numbers.
        why : str
            The likely reason, when it is not.

        Examples
        --------
        >>> from milc.experiments import Result
        >>> res = Result("b1", "Basis ILC")
        >>> res.verdict("converges", False, "ρ = 1.2", why="the model is too coarse")
        >>> res.verdicts[0].measured
        'ρ = 1.2. Likely reason: the model is too coarse'
        """
        if not ok and why:
            measured = f"{measured}. Likely reason: {why}"
        self.verdicts.append(Verdict(self.name, claim, bool(ok), measured))


def um(x: Any) -> str:
    """Metres as a µm string, per axis when an array."""
    a = np.atleast_1d(np.asarray(x, dtype=float)) * 1e6
    return "/".join(f"{v:.3g}" for v in a) + " µm"


def fmt(x: Any, p: int = 3) -> str:
    a = np.atleast_1d(np.asarray(x, dtype=float))
    return "/".join(f"{v:.{p}g}" for v in a)


def markdown_text(text: str) -> str:
    """``text`` with every character that Markdown would read as markup backslash-escaped
    (``m3*b32y`` stays ``m3*b32y``, not an emphasis), for the report's generated text."""
    return re.sub(r"([\\`*_\[\]<>|$~#])", r"\\\1", text)


def md_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A Markdown table; cells are escaped unless a cell is one code span (`` `name` ``)."""

    def cell(v: Any) -> str:
        if isinstance(v, (float, np.floating)):
            return f"{v:.4g}"
        t = str(v)
        return t if len(t) > 1 and t[0] == t[-1] == "`" else markdown_text(t)

    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(cell(v) for v in r) + " |" for r in rows]
    return "\n".join(out)


class Context:
    """Configuration, output directory and a cache of runs shared between experiments."""

    def __init__(self, cfg: Config, out: Path, executor: Any = None):
        self.cfg = cfg
        self.executor = executor  # where sweeps run: see milc.sweep
        self.out = out
        self.n: int = cfg["run"]["n"]
        self.trials: int = cfg["run"]["trials"]
        self.progress: bool = cfg["run"]["progress"]
        self.seed: int = cfg["seed"]
        self.base_params: Params = cfg.params()
        self._cache: dict[Any, Any] = {}

    # -- plants and references -------------------------------------------------------
    def params(self, **over: Any) -> Params:
        return self.base_params.replace(**over) if over else self.base_params

    def plant(self, fidelity: str = "realistic", input: str = "force",  # noqa: A002
              params: Params | None = None) -> WireBonder:  # fmt: skip
        """A fresh plant (trial counter at 0, so every run sees the same noise streams)."""
        return WireBonder(params or self.base_params, fidelity=fidelity, input=input,
                          seed=self.seed)  # fmt: skip

    def reference(self, wb: WireBonder, scale: Sequence[float] = (1.0, 1.0, 1.0)) -> R.Reference:
        """The task of [reference] (:func:`milc.wirebonder.paper_task`); ``scale`` changes each
        distance by that factor and its duration by √factor, so the peak acceleration stays
        the same (Fig. III.7)."""
        rc = self.cfg["reference"]
        return paper_task(wb, self.n, scale, distance=rc["distance"], duration=rc["duration"],
                          start=rc["start"], profile=rc["profile"])  # fmt: skip

    def changed_scales(self) -> list[tuple[float, float, float]]:
        """Setpoint scales of the trials after the change (III.7–III.8): all axes change,
        then the opposite way, then the same again, then X and Y only."""
        c = self.cfg["reference"]["change"]
        up, dn = 1 + c, 1 - c
        seq = [(up, dn, up), (dn, up, dn), (dn, up, dn), (up, dn, dn)]
        k = self.cfg["iii7"]["trials_after"]
        return [seq[i % 4] if i < 4 else seq[2 + i % 2] for i in range(k)]

    def shift(self, wb: WireBonder) -> float:
        s = self.cfg["reference"]["shift"]
        return 0.5 + wb.delay if s == "auto" else float(s)

    def basis_for(self, name: str, wb: WireBonder, params: Params | None = None
                  ) -> Callable[[R.Reference], Any]:  # fmt: skip
        """Ψ of ``name`` for each trial's reference, built once for a run of trials on the
        same reference (the trials of a sweep's point reuse it instead of allocating the
        lifted columns afresh each trial)."""
        sh = self.shift(wb)
        p = params or wb.params
        last: list[Any] = []  # [reference, its basis]

        def psi(ref: R.Reference) -> Any:
            if not last or last[0] is not ref:
                last[:] = [ref, basis(name, ref, p, shift=sh)]
            return last[1]

        return psi

    # -- normalisation ---------------------------------------------------------------
    def scales(self, wb: WireBonder, ref: R.Reference) -> PaperScales:
        """The paper's normalisation of this plant on ``ref`` (:func:`milc.wirebonder.paper_scales`:
        the feedback-only max error per axis and the peak of the nominal rigid-model
        feedforward per input), computed once per plant and task."""
        key = ("scales", wb.params, wb.fidelity, wb.input, ref.n, tuple(np.ravel(ref.pos[::97])))
        return cast(PaperScales, self.cached(key, lambda: paper_scales(wb, ref)))

    def weights(self, wb: WireBonder, ref: R.Reference, we: Any, wf: Any,
                wdf: Any = 0.0) -> PaperWeights:  # fmt: skip
        """SI weights equivalent to ``we``, ``wf``, ``wdf`` on normalised signals
        (:func:`milc.wirebonder.paper_weights`)."""
        return paper_weights(wb, ref, we, wf, wdf, scales=self.scales(wb, ref))

    def J(self, wb: WireBonder, full: bool = False) -> BlockToeplitz:
        """The true J0 of ``wb`` (exact linearisation), full or block-diagonal."""
        key = ("J", wb.params, wb.fidelity, wb.input, self.n, full)

        def build() -> BlockToeplitz:
            j0 = wb.process_sensitivity(self.n)
            return j0 if full else j0.block_diagonal()

        return cast(BlockToeplitz, self.cached(key, build))

    def model_J(self, wb: WireBonder, full: bool = False) -> BlockToeplitz:
        """The learning model J per ``run.model``: the true J0 (``"linearised"``) or J from
        an FRF measured on the plant (``"identified"``, paper App. C: random-phase multisines,
        4 realisations × 4 periods of 2000 samples while X and Y scan at 50 and 40 mm/s, so
        Coulomb friction stays out of the small-signal dynamics; IFFT of the FRF up to
        fs/4)."""
        if self.cfg["run"]["model"] == "linearised":
            return self.J(wb, full)
        key = ("Jid", wb.params, wb.fidelity, wb.input, self.n, full)
        if key not in self._cache:
            import warnings

            from .. import ident

            amp = np.array([0.3, 0.3, 0.03])
            if wb.input == "current":
                p = wb.params
                amp = amp / np.array([p.kx, p.ky, p.a * p.kz])
            plant = WireBonder(wb.params, fidelity=wb.fidelity, input=wb.input,
                               seed=self.seed + 1000)  # fmt: skip
            ms = ident.multisine(plant.fs, 2000, 5.0, 2500.0, nu=3, periods=4, amplitude=amp,
                                 realisations=4, seed=self.seed)  # fmt: skip
            ref = ident.scan(ms.n, plant.fs, [0.05, 0.04, 0.0], [0.0, 0.0, plant.equilibrium_z()])
            frf = ident.estimate_frf(ident.run_experiment(plant, ms, ref))
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # time-limitedness is reported, not fatal here
                self._cache[key] = BlockToeplitz.from_frf(
                    frf.freqs_full, frf.on_grid(), self.n, plant.fs, block_diagonal=not full
                )
        return cast(BlockToeplitz, self._cache[key])

    def changing_references(self) -> list[R.Reference]:
        """The trials of III.7–III.8: the task ``run.trials`` times, then the changed
        setpoints of :meth:`changed_scales` (the same objects on every call, so runs on them
        are cached)."""

        def build() -> list[R.Reference]:
            wb0 = self.plant()
            r = self.reference(wb0)
            return [r] * self.trials + [self.reference(wb0, s) for s in self.changed_scales()]

        return cast(list[R.Reference], self.cached("iii7_refs", build))

    def norm_optimal_study(self, refs: Sequence[R.Reference]) -> TrialHistory:
        """Standard norm-optimal ILC (II.4–II.6) on a fresh plant over ``refs``, full model J,
        the [weights] on normalised signals; cached by the references."""

        def go() -> TrialHistory:
            wb = self.plant()
            w = self.cfg["weights"]
            We, Wf, Wdf = self.weights(wb, refs[0], w["we"], w["wf"], w["wdf"])
            learner = NormOptimalILC(self.model_J(wb, True), We, Wf, Wdf, tol=1e-8, maxiter=2000)
            return run_trials(wb, learner, None, refs, progress=self.progress)

        key = ("norm_optimal", tuple(id(r) for r in refs))
        return cast(TrialHistory, self.cached(key, go))

    def cached(self, key: Any, fn: Callable[[], Any]) -> Any:
        """``fn()``, computed once per ``key`` and shared between experiments."""
        if key not in self._cache:
            self._cache[key] = fn()
        return self._cache[key]

    def basis_study(self, name: str, refs: Sequence[R.Reference] | None = None, *,
                    full_J: bool = False, fidelity: str = "realistic", input: str = "force",  # noqa: A002
                    params: Params | None = None, basis_params: Params | None = None,
                    we: float | None = None, wf: float | None = None,
                    trials: int | None = None, label: str = "",
                    unexcited: str = "raise") -> dict[str, Any]:  # fmt: skip
        """Basis ILC on a fresh plant: θ0 = 0 (trial 0 feedback only), the [weights] on
        normalised signals, J = J0 (block-diagonal unless ``full_J``); the paper's law
        (``unexcited="raise"``) unless told. Cached by arguments."""
        w = self.cfg["weights"]
        we = w["we"] if we is None else we
        wf = w["wf"] if wf is None else wf
        key = ("study", name, None if refs is None else tuple(id(r) for r in refs), full_J,
               fidelity, input, params, basis_params, we, wf, trials, unexcited)  # fmt: skip

        def go() -> dict[str, Any]:
            wb = self.plant(fidelity, input, params)
            rs = list(refs) if refs is not None else [self.reference(wb)] * (trials or self.trials)
            J = self.model_J(wb, full_J)
            We, Wf, Wdf = self.weights(wb, rs[0], we, wf, w["wdf"])
            learner = BasisILC(J, We, Wf, Wdf, unexcited=unexcited)  # type: ignore[arg-type]
            bf = self.basis_for(name, wb, basis_params)
            h = run_trials(wb, learner, bf, rs, progress=self.progress)
            a = learner.analyze(bf(rs[0]), true_J=self.J(wb, True))
            return {"history": h, "plant": wb, "learner": learner, "refs": rs, "analysis": a,
                    "basis_for": bf, "label": label or name}  # fmt: skip

        return cast(dict[str, Any], self.cached(key, go))

    # -- outputs ---------------------------------------------------------------------
    def save_data(self, res: Result, stem: str, **arrays: Any) -> None:
        path = self.out / res.name / f"{stem}.npz"
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(path, **{k: np.asarray(v) for k, v in arrays.items()})  # type: ignore[arg-type]
        res.data.append(str(path.relative_to(self.out)))

    def save_fig(self, res: Result, fig: Any, stem: str, caption: str) -> None:
        import matplotlib.pyplot as plt

        path = self.out / res.name / f"{stem}.png"
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=110)
        plt.close(fig)
        res.figures.append((str(path.relative_to(self.out)), caption))


def pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_max_errors(ax: Any, h: TrialHistory, norm: NDArray[np.float64], style: str = "o-",
                    label: str = "", axes: Sequence[int] = (0, 1, 2)) -> None:  # fmt: skip
    """Max |e| per trial, normalised per axis by ``norm`` (feedback-only), trials from 1."""
    k = np.arange(1, h.trials + 1)
    for c in axes:
        ax.semilogy(k, h.max_abs_error[:, c] / norm[c], style, ms=3, color=f"C{c}",
                    label=f"{label}{AXES[c]}")  # fmt: skip
    ax.set_xlabel("trial")
    ax.set_ylabel("max |e| / feedback-only max |e|")
    ax.grid(True, which="both", lw=0.3)


def theta_table(names: Sequence[str], learnt: Any, true: Any) -> str:
    rows = []
    for nm, a, b in zip(names, learnt, true, strict=True):
        rel = (a / b - 1) * 100 if b != 0 else math.nan
        dev = "—" if math.isnan(rel) else f"{rel:+.1f} %"
        rows.append([f"`{nm}`", f"{a:.5g}", f"{b:.5g}", dev])
    return md_table(["θ", "learnt", "plant", "deviation"], rows)
