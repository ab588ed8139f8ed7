"""The paper's study end to end (``milc reproduce``): experiments, verdicts, report.

:data:`EXPERIMENTS` maps each name to its function; :func:`reproduce` runs a selection and
writes, under the output directory, one folder per experiment (PNG figures, ``.npz`` data),
``verdicts.csv``, ``config.toml`` (the effective configuration), ``report.md`` and
``report.html`` (the same page, self-contained apart from the figures).
Every verdict is computed from the data of this run.
"""

from __future__ import annotations

import csv
import html
import re
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

from . import extras, fleet, fleet_prior, laws, paper, unexcited
from . import rational as rational_extras
from . import rational_wb as rational_wb_extras
from . import selection as selection_extras
from . import zaxis as zaxis_extras
from ._common import Context, Result, Verdict
from ._common import markdown_text as _markdown_text
from ._config import Config, ConfigError, load_config
from ._preflight import RunError, preflight, staging

__all__ = ["EXPERIMENTS", "Config", "ConfigError", "Result", "RunError", "Verdict",
           "claims_summary", "load_config", "reproduce", "write_report"]  # fmt: skip

EXPERIMENTS: dict[str, Callable[[Context], Result]] = {
    "b1": paper.b1,
    "iii2_5": paper.iii2_5,
    "iii6": paper.iii6,
    "iii7_8": paper.iii7_8,
    "iii9": paper.iii9,
    "iv1": paper.iv1,
    "v2": paper.v2,
    "d1_2": paper.d1_2,
    "extra_a": extras.extra_a,
    "extra_b": extras.extra_b,
    "extra_c": extras.extra_c,
    "extra_d": unexcited.extra_d,
    "extra_rational": rational_extras.extra_rational,
    "extra_sk_iv": rational_extras.extra_sk_iv,
    "extra_rational_wb": rational_wb_extras.extra_rational_wb,
    "extra_select": selection_extras.extra_select,
    "extra_zaxis": zaxis_extras.extra_zaxis,
    "extra_d_grid": fleet.extra_d_grid,
    "extra_fleet": fleet.extra_fleet,
    "extra_fleet_prior": fleet_prior.extra_fleet_prior,
    "extra_e": laws.extra_e,
}


def claims_summary(verdicts: Iterable[Verdict]) -> str:
    """How many claims reproduced, in all and of the paper's own experiments (those whose
    name does not start with ``extra_``).

    Parameters
    ----------
    verdicts : iterable of Verdict
        The verdicts of a run (``Result.verdicts``, or read back from ``verdicts.csv``).

    Returns
    -------
    str
        The line ``milc reproduce`` prints and the report shows.

    Examples
    --------
    >>> from milc.experiments import Verdict, claims_summary
    >>> claims_summary([Verdict("b1", "θ within 1 %", True, "0.09 %"),
    ...                 Verdict("extra_a", "standard ILC jumps", False, "×1.2")])
    "1 of 2 claims reproduced (1 of the paper's 1)"
    """
    vs = list(verdicts)
    paper = [v for v in vs if not v.experiment.startswith("extra_")]
    return (f"{sum(v.reproduced for v in vs)} of {len(vs)} claims reproduced "
            f"({sum(v.reproduced for v in paper)} of the paper's {len(paper)})")  # fmt: skip


def select(only: str | Sequence[str] | None) -> list[str]:
    """Experiment names from ``--only`` (comma-separated); ValueError for unknown names."""
    if only is None or only == "" or only == []:
        return list(EXPERIMENTS)
    names = [
        s.strip().lower().replace("-", "_").replace(".", "")
        for s in (only.split(",") if isinstance(only, str) else only)
        if s.strip()
    ]
    if not names:
        raise ValueError(f"--only: {only!r} names no experiment; expected some of "
                         f"{list(EXPERIMENTS)}")  # fmt: skip
    bad = [n for n in names if n not in EXPERIMENTS]
    if bad:
        raise ValueError(f"--only: unknown experiment(s) {bad}; expected some of "
                         f"{list(EXPERIMENTS)}")  # fmt: skip
    return [n for n in EXPERIMENTS if n in names]


def reproduce(cfg: Config, out: str | Path, only: str | Sequence[str] | None = None,
              echo: Callable[[str], None] | None = None,
              executor: Any = None) -> list[Result]:  # fmt: skip
    """Run the selected experiments into ``out`` and write the report; returns the results.

    Everything the configuration implies is constructed first (:func:`preflight`: a
    :class:`ConfigError` naming key and file); the run writes into a temporary folder beside
    ``out`` that replaces ``out`` only when every experiment has finished, so a failure
    (:class:`RunError`, naming the experiment) leaves nothing half-written. ``executor`` is
    where the sweeps run (see :func:`milc.sweep`: None, an int, an executor); it changes no
    number of the report.

    Parameters
    ----------
    cfg : Config
        The configuration (:func:`load_config`).
    out : str or path
        The output directory (replaced when the run has finished).
    only : str or sequence of str, optional
        Names of :data:`EXPERIMENTS` to run (comma-separated in a string; default all).
    echo : callable, optional
        Called with a line per verdict and per finished experiment.
    executor : None, int or executor
        Where the sweeps run.

    Returns
    -------
    list of Result
        One per experiment run, in the order of :data:`EXPERIMENTS`.

    Raises
    ------
    ValueError
        An unknown experiment name.
    ConfigError
        A configuration that does not construct (naming key and file).
    RunError
        An experiment failed (naming it); ``out`` is left as it was.

    Examples
    --------
    >>> import os, tempfile
    >>> from milc.experiments import load_config, reproduce
    >>> out = os.path.join(tempfile.mkdtemp(), "report")
    >>> (res,) = reproduce(load_config(quick=True), out, only="iv1")
    >>> res.name, all(v.reproduced for v in res.verdicts)
    ('iv1', True)
    >>> sorted(p for p in os.listdir(out) if not os.path.isdir(os.path.join(out, p)))
    ['config.toml', 'report.html', 'report.md', 'verdicts.csv']
    """
    names = select(only)
    results = []
    with staging(out) as outp:
        ctx = Context(cfg, outp, executor)
        preflight(ctx, names)
        for name in names:
            t0 = time.perf_counter()
            try:
                res = EXPERIMENTS[name](ctx)
            except Exception as exc:
                cause = (str(exc).strip().splitlines() or [""])[0]
                raise RunError(f"[{name}] failed: {type(exc).__name__}: {cause}") from exc
            res.seconds = time.perf_counter() - t0
            results.append(res)
            if echo is not None:
                for v in res.verdicts:
                    mark = "REPRODUCED" if v.reproduced else "NOT reproduced"
                    echo(f"[{name}] {mark}: {v.claim} — {v.measured}")
                echo(f"[{name}] done in {res.seconds:.1f} s")
        (outp / "config.toml").write_text(cfg.to_toml(), encoding="utf-8")
        write_report(results, outp, cfg)
    return results


def write_report(results: Sequence[Result], out: Path, cfg: Config) -> Path:
    """``verdicts.csv``, ``report.md`` and ``report.html`` (figures, tables, verdicts).

    Parameters
    ----------
    results : sequence of Result
        The experiments' results (:func:`reproduce`).
    out : path
        The directory to write into (existing; figure paths are relative to it).
    cfg : Config
        The configuration the results were computed with (summarised in the report).

    Returns
    -------
    path
        The path of ``report.md``.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> from milc.experiments import Result, load_config, write_report
    >>> res = Result("b1", "B.1: the rigid wire bonder")
    >>> res.verdict("θ within 1 %", True, "0.09 %")
    >>> md = write_report([res], Path(tempfile.mkdtemp()), load_config())
    >>> md.name, "1 of 1 claims reproduced" in md.read_text(encoding="utf-8")
    ('report.md', True)
    """
    with open(out / "verdicts.csv", "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["experiment", "claim", "reproduced", "measured"])
        for r in results:
            for v in r.verdicts:
                w.writerow([v.experiment, v.claim, v.reproduced, v.measured])
    lines = [
        "# milc reproduce: the paper's study on the virtual wire bonder",
        "",
        "Paper: *Multivariable Iterative Learning Control for Flexible Tasks with Application "
        "to Semiconductor Bonding Machines*. Every verdict below is computed from the data of "
        "this run (`verdicts.csv`); nothing is written in by hand.",
        "",
        f"- configuration: `{cfg.source}`{' with --quick' if cfg.quick else ''} "
        "(effective values in `config.toml`)",
        f"- trial length {cfg['run']['n']} samples, {cfg['run']['trials']} repeated trials, "
        f"seed {cfg['seed']}",
        "- weights: the paper's We, Wf, WΔf act on *normalised* signals; in SI units "
        "We = we / e_scale² and Wf = wf / f_scale² per axis, with e_scale the feedback-only "
        "max error of the axis and f_scale the peak of the nominal rigid-model feedforward "
        "(Ψ1, or Ψm for currents) on the task",
        (
            "- J: the plant's exact process sensitivity J0, linearised for a sliding stage "
            "(Coulomb friction is a constant force there, learnt by the sign(v) columns)"
            if cfg["run"]["model"] == "linearised"
            else "- J: identified from an FRF measured on the plant with "
            "random-phase multisines while X and Y scan (App. C; the analysis uses the true J0)"
        )
        + " (block-diagonal unless stated); basis time shift 0.5 sample (ZOH) + the plant's "
        "input delay",
        "- plants: `milc.wirebonder.AB383_LIKE` (illustrative values) with the `[plant]` "
        "overrides; *realistic* fidelity (friction, pivot-stiffness polynomial, flexible "
        "modes, cross-coupling, 0.7-sample delay, ripple, motor-constant errors, quantisation, "
        "noise) for the experiments on the machine, *rigid* (exactly A.1) for the paper's "
        "simulations B.1 and D.1–D.2; force inputs, currents for V.2 and D.1–D.2",
        "- references: 7th-order point-to-point moves, all axes at once with different motion "
        "and start times; setpoint changes scale each distance by 1 ± change and its duration "
        "by √(1 ± change), keeping the peak acceleration",
        f"- **{claims_summary(v for r in results for v in r.verdicts)}**",
        "",
        "## Verdicts",
        "",
        "| experiment | claim | verdict | measured |",
        "|---|---|---|---|",
    ]
    for r in results:
        for v in r.verdicts:
            mark = "✅ reproduced" if v.reproduced else "❌ not reproduced"
            claim, measured = _markdown_text(v.claim), _markdown_text(v.measured)
            lines.append(f"| {_markdown_text(r.name)} | {claim} | {mark} | {measured} |")
    for r in results:
        lines += ["", f"## {r.title}", "", f"*`{r.name}`, {r.seconds:.1f} s*", ""]
        for v in r.verdicts:
            mark = "**reproduced**" if v.reproduced else "**not reproduced**"
            lines.append(f"- {mark}: {_markdown_text(v.claim)} — {_markdown_text(v.measured)}")
        lines.append("")
        for note in r.notes:
            lines += [note, ""]
        for title, table in r.tables:
            lines += [f"**{title}**", "", table, ""]
        for path, caption in r.figures:
            lines += [f"![{Path(path).stem}]({path})", "", f"*{caption}*", ""]
        if r.data:
            lines += ["Data: " + ", ".join(f"`{d}`" for d in r.data), ""]
    report = out / "report.md"
    report.write_text("\n".join(lines) + "\n", encoding="utf-8")
    (out / "report.html").write_text(_html(lines), encoding="utf-8")
    return report


def _inline(text: str) -> str:
    # backslash escapes become placeholders first, so that no rule below reads them as markup
    t = re.sub(r"\\([!-/:-@[-`{-~])", lambda m: f"\x00{ord(m.group(1))}\x00", text)
    t = html.escape(t, quote=False)
    t = re.sub(r"`([^`]+)`", r"<code>\1</code>", t)
    t = re.sub(r"\*\*([^*]+)\*\*", r"<b>\1</b>", t)
    t = re.sub(r"(?<![\w*])\*([^*]+)\*(?![\w*])", r"<i>\1</i>", t)
    t = re.sub(r"\[([^\]]+)\]\(([^)]+)\)", r'<a href="\2">\1</a>', t)
    return re.sub(r"\x00(\d+)\x00", lambda m: html.escape(chr(int(m.group(1))), quote=False), t)


def _html(lines: Sequence[str]) -> str:
    """The report's Markdown subset (headings, lists, tables, images) as one HTML page."""
    out = ["<!doctype html><meta charset='utf-8'><title>milc reproduce</title>",
           "<style>body{font-family:sans-serif;max-width:1100px;margin:auto}table{border-"
           "collapse:collapse}td,th{border:1px solid #ccc;padding:2px 6px;font-size:90%}"
           "img{max-width:100%}</style>"]  # fmt: skip
    in_list = in_table = False
    for ln in lines:
        if in_list and not ln.startswith("- "):
            out.append("</ul>")
            in_list = False
        if in_table and not ln.startswith("|"):
            out.append("</table>")
            in_table = False
        if ln.startswith("## "):
            out.append(f"<h2>{_inline(ln[3:])}</h2>")
        elif ln.startswith("# "):
            out.append(f"<h1>{_inline(ln[2:])}</h1>")
        elif ln.startswith("- "):
            if not in_list:
                out.append("<ul>")
                in_list = True
            out.append(f"<li>{_inline(ln[2:])}</li>")
        elif ln.startswith("|"):
            cells = [c.strip() for c in re.split(r"(?<!\\)\|", ln.strip())[1:-1]]
            if all(set(c) <= {"-"} for c in cells):
                continue
            tag = "th" if not in_table else "td"
            if not in_table:
                out.append("<table>")
                in_table = True
            out.append("<tr>" + "".join(f"<{tag}>{_inline(c)}</{tag}>" for c in cells) + "</tr>")
        elif ln.startswith("!["):
            m = re.match(r"!\[([^\]]*)\]\(([^)]+)\)", ln)
            if m:
                out.append(f'<p><img src="{html.escape(m.group(2))}" alt="{m.group(1)}"></p>')
        elif ln.strip():
            out.append(f"<p>{_inline(ln)}</p>")
    if in_list:
        out.append("</ul>")
    if in_table:
        out.append("</table>")
    return "\n".join(out) + "\n"
