"""The paper's study end to end (``milc reproduce``): experiments, verdicts, report.

:data:`EXPERIMENTS` maps each name to its function; :func:`reproduce` runs a selection and
writes, under the output directory, one folder per experiment (PNG figures, ``.npz`` data),
``verdicts.csv``, ``config.toml`` (the effective configuration) and ``report.md``.
Every verdict is computed from the data of this run.
"""

from __future__ import annotations

import csv
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from . import extras, paper
from ._common import Context, Result, Verdict
from ._config import Config, ConfigError, load_config

__all__ = ["EXPERIMENTS", "Config", "ConfigError", "Result", "Verdict", "load_config",
           "reproduce", "write_report"]  # fmt: skip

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
}


def select(only: str | Sequence[str] | None) -> list[str]:
    """Experiment names from ``--only`` (comma-separated); ValueError for unknown names."""
    if only is None or only == "" or only == []:
        return list(EXPERIMENTS)
    names = [s.strip().lower().replace("-", "_").replace(".", "")
             for s in (only.split(",") if isinstance(only, str) else only) if s.strip()]
    bad = [n for n in names if n not in EXPERIMENTS]
    if bad:
        raise ValueError(f"--only: unknown experiment(s) {bad}; expected some of "
                         f"{list(EXPERIMENTS)}")  # fmt: skip
    return [n for n in EXPERIMENTS if n in names]


def reproduce(cfg: Config, out: str | Path, only: str | Sequence[str] | None = None,
              echo: Callable[[str], None] | None = None) -> list[Result]:  # fmt: skip
    """Run the selected experiments into ``out`` and write the report; returns the results."""
    names = select(only)
    outp = Path(out)
    outp.mkdir(parents=True, exist_ok=True)
    ctx = Context(cfg, outp)
    results = []
    for name in names:
        t0 = time.perf_counter()
        res = EXPERIMENTS[name](ctx)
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
    """``verdicts.csv`` and ``report.md`` (figures, tables, verdicts) in ``out``."""
    with open(out / "verdicts.csv", "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["experiment", "claim", "reproduced", "measured"])
        for r in results:
            for v in r.verdicts:
                w.writerow([v.experiment, v.claim, v.reproduced, v.measured])
    n_ok = sum(v.reproduced for r in results for v in r.verdicts)
    n_all = sum(len(r.verdicts) for r in results)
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
        "- J: the plant's exact linearised process sensitivity J0 (block-diagonal unless "
        "stated); basis time shift 0.5 sample (ZOH) + the plant's input delay",
        f"- **{n_ok} of {n_all} claims reproduced**",
        "",
        "## Verdicts",
        "",
        "| experiment | claim | verdict | measured |",
        "|---|---|---|---|",
    ]
    for r in results:
        for v in r.verdicts:
            mark = "✅ reproduced" if v.reproduced else "❌ not reproduced"
            cells = (c.replace("|", "\\|") for c in (v.claim, v.measured))
            lines.append(f"| {r.name} | {next(cells)} | {mark} | {next(cells)} |")
    for r in results:
        lines += ["", f"## {r.title}", "", f"*`{r.name}`, {r.seconds:.1f} s*", ""]
        for v in r.verdicts:
            mark = "**reproduced**" if v.reproduced else "**not reproduced**"
            lines.append(f"- {mark}: {v.claim} — {v.measured}")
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
    return report
