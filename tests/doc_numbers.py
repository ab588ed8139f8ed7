"""Figures in the prose (README, docs/) against the runs they come from.

Each ``check_*`` takes the texts and returns a list of disagreements (empty when the prose
says what the run gave); the tests call them on the repository's files and on copies edited
by hand, which must disagree. A figure agrees when the run's value, rounded to the decimals
the prose shows, is the figure shown.
"""

from __future__ import annotations

import csv
import io
import re
from collections import Counter
from typing import Any

from milc.experiments import Verdict, claims_summary

NUMBER = r"(\d+(?:\.\d+)?)"


def agrees(shown: str, value: float) -> bool:
    """``shown`` (as printed in the prose) is ``value`` rounded to its decimals."""
    decimals = len(shown.split(".")[1]) if "." in shown else 0
    return abs(round(value, decimals) - float(shown)) < 0.5 * 10.0**-decimals * 1e-6


def between(text: str, name: str) -> str:
    """The part of ``text`` between ``<!-- name:start -->`` and ``<!-- name:end -->``."""
    m = re.search(rf"<!-- {name}:start -->(.*?)<!-- {name}:end -->", text, re.S)
    if m is None:
        raise ValueError(f"no <!-- {name}:start --> … <!-- {name}:end --> block")
    return m.group(1)


def verdicts(csv_text: str) -> list[Verdict]:
    """The verdicts of a run, from its ``verdicts.csv``."""
    rows = csv.DictReader(io.StringIO(csv_text))
    return [Verdict(r["experiment"], r["claim"], r["reproduced"] == "True", r["measured"])
            for r in rows]  # fmt: skip


def check_claim_counts(pages: dict[str, str], report_md: str, csv_text: str) -> list[str]:
    """Claim counts on every page (``N of the paper's M claims``, ``K of L with the
    experiments beyond it``) and the report's own summary against ``verdicts.csv``."""
    vs = verdicts(csv_text)
    paper = [v for v in vs if not v.experiment.startswith("extra_")]
    want_paper = (sum(v.reproduced for v in paper), len(paper))
    want_all = (sum(v.reproduced for v in vs), len(vs))
    bad = []
    summary = claims_summary(vs)
    if f"**{summary}**" not in report_md:
        bad.append(f"report.md: its summary is not {summary!r} (verdicts.csv)")
    table = re.findall(r"^\| \S+ \| .* \| (✅|❌) [^|]+ \|", report_md, re.M)
    if Counter(table) != Counter("✅" if v.reproduced else "❌" for v in vs):
        bad.append("report.md: its verdict table is not the run of verdicts.csv")
    for name, text in pages.items():
        text = " ".join(text.split())
        found_paper = re.findall(rf"{NUMBER} of the paper's {NUMBER} claims", text)
        found_all = re.findall(rf"{NUMBER} of {NUMBER} with the experiments beyond", text)
        if not found_paper or not found_all:
            bad.append(f"{name}: no claim counts found")
        for got in found_paper:
            if tuple(map(int, got)) != want_paper:
                bad.append(f"{name}: {got[0]} of the paper's {got[1]} claims, verdicts.csv "
                           f"says {want_paper[0]} of {want_paper[1]}")  # fmt: skip
        for got in found_all:
            if tuple(map(int, got)) != want_all:
                bad.append(f"{name}: {got[0]} of {got[1]} claims in all, verdicts.csv says "
                           f"{want_all[0]} of {want_all[1]}")  # fmt: skip
    return bad


def check_not_reproduced(page: str, csv_text: str) -> list[str]:
    """The page's list of claims not reproduced (one bullet per claim, starting with the
    experiment's name) names each claim that ``verdicts.csv`` has not reproduced."""
    listed = Counter(re.findall(r"^- `(\w+)`", between(page, "not-reproduced"), re.M))
    want = Counter(v.experiment for v in verdicts(csv_text) if not v.reproduced)
    bad = []
    for exp in sorted(set(listed) | set(want)):
        if listed[exp] != want[exp]:
            bad.append(f"not reproduced in {exp}: the page lists {listed[exp]} claim(s), "
                       f"verdicts.csv has {want[exp]}")  # fmt: skip
    return bad


UNITS = {"ms": 1e-3, "s": 1.0, "µs": 1e-6, "MB": 1e6, "GB": 1e9, "TB": 1e12, "M": 1e6, "k": 1e3,
         "×": 1.0}  # fmt: skip
FIGURE = re.compile(rf"{NUMBER} ?(ms|µs|s|MB|GB|TB|M|k|×)(?![\w\d])")


def figures(text: str) -> list[tuple[str, str]]:
    """(number as shown, unit) of each figure with a unit in ``text``."""
    return FIGURE.findall(text)


def check_headline(readme: str, benchmarks: str) -> list[str]:
    """Every figure of the README's headline table is in a table of the benchmarks page
    (the same value in the same unit family, to the digits the README shows)."""
    rows = [ln for ln in between(readme, "headline").splitlines() if ln.startswith("| ")][1:]
    values = [(float(v) * UNITS[u], u) for ln in benchmarks.splitlines() if ln.startswith("|")
              for v, u in figures(ln)]  # fmt: skip
    bad = []
    for row in rows:
        for shown, unit in figures(row):
            scale = UNITS[unit]
            family = {"×"} if unit == "×" else set(UNITS) - {"×"}
            if not any(u in family and agrees(shown, v / scale) for v, u in values):
                bad.append(f"README headline {shown} {unit} ({row.split('|')[1].strip()}): "
                           "in no table of docs/benchmarks.md")  # fmt: skip
    return bad


def compare(where: str, shown: dict[str, re.Match[str] | None],
            run: dict[str, list[float]]) -> list[str]:  # fmt: skip
    """Each figure the prose shows (the groups of ``shown[key]``) against ``run[key]``."""
    bad = []
    for key, m in shown.items():
        if m is None:
            bad.append(f"{where}: no {key} figures")
            continue
        for figure, value in zip(m.groups(), run[key], strict=True):
            if not agrees(figure, value):
                bad.append(f"{where} {key}: {figure}, the run gives {value:g}")
    return bad


def check_gantry(readme: str, result: dict[str, Any]) -> list[str]:
    """The README's gantry figures against what ``examples/gantry.py``'s ``main`` returned."""
    text = " ".join(between(readme, "gantry").split())
    theta = result["history"].named_theta().as_dict()
    run = {
        "fall": list(result["first"] / result["converged"]),
        "masses": [theta["m_x"], theta["m_y"]],
        "friction": [theta["fc_y"]],
        "jump": list(result["new"] / result["converged"]),
    }
    patterns = {
        "fall": rf"errors fall {NUMBER}× \(x[^)]*\) and {NUMBER}× \(y\)",
        "masses": rf"masses {NUMBER} and {NUMBER} kg",
        "friction": rf"friction {NUMBER} N",
        "jump": rf"at {NUMBER}× \(x\) and {NUMBER}× \(y\) the converged error",
    }
    return compare("README gantry", {k: re.search(p, text) for k, p in patterns.items()}, run)


def check_flexible(readme: str, csv_text: str) -> list[str]:
    """The README's flexible-axis figures against the snapshot's ``extra_rational`` verdicts."""
    text = " ".join(between(readme, "flexible").split())
    run = " ".join(v.measured for v in verdicts(csv_text) if v.experiment == "extra_rational")
    got = {
        "deviation": re.search(rf"largest deviation {NUMBER} %", run),
        "converged": re.search(rf"polynomial {NUMBER} µm, rational {NUMBER} µm", run),
        "changed": re.search(
            rf"polynomial (\S+)/{NUMBER} µm .*?rational {NUMBER}/{NUMBER} µm", run
        ),
    }
    shown = {
        "deviation": re.search(rf"exact inverse within {NUMBER} %", text),
        "converged": re.search(
            rf"converges to {NUMBER} µm where a polynomial basis stops at "
            rf"{NUMBER} µm",
            text,
        ),  # fmt: skip
        "changed": re.search(
            rf"stay at {NUMBER} / {NUMBER} µm \(polynomial: {NUMBER} / "
            rf"{NUMBER} µm\)",
            text,
        ),  # fmt: skip
    }
    if any(m is None for m in got.values()):
        return ["verdicts.csv: no extra_rational figures"]
    values = {
        "deviation": [float(got["deviation"][1])],
        "converged": [float(got["converged"][2]), float(got["converged"][1])],
        "changed": [
            float(got["changed"][3]),
            float(got["changed"][4]),
            float(got["changed"][1]),
            float(got["changed"][2]),
        ],  # fmt: skip
    }
    return compare("README flexible axes", shown, values)


def check_readme_example(readme: str, output: str) -> list[str]:
    """The sentence under the README's example (max errors of the first and the last trial,
    x/y/z) against what the example printed (the max errors per trial, in µm)."""
    text = " ".join(between(readme, "example").split())
    m = re.search(
        rf"falls from {NUMBER}/{NUMBER}/{NUMBER} µm .*? to {NUMBER}/{NUMBER}/{NUMBER} µm", text
    )
    if m is None:
        return ["README example: no 'falls from … to …' sentence"]
    table = re.search(r"\[\[(.*?)\]\]", output, re.S)
    if table is None:
        return ["the example printed no max errors"]
    rows = [[float(v) for v in row.split()] for row in re.split(r"\]\s*\[", table.group(1))]
    want = rows[0] + rows[-1]
    pairs = zip(m.groups(), want, strict=True)
    return [f"README example: {shown} µm, the run gives {value:g}" for shown, value in pairs
            if not agrees(shown, value)]  # fmt: skip


def edited(text: str, old: str, new: str) -> str:
    """``text`` with its first ``old`` replaced by ``new`` (a figure edited by hand)."""
    assert old in text, old
    return text.replace(old, new, 1)


def check_fleet_prior(guide: str, data: dict[str, Any]) -> list[str]:
    """The fleet guide's study figures against the ``extra_fleet_prior`` run's data (its
    ``.npz``): trials to tolerance under both weightings, false alarms and detections, and
    the bound the builds' exact θ put on detecting +10 % on m3."""
    import numpy as np

    text = " ".join(between(guide, "fleet-prior").split())
    starts = ("zero", "learnt", "commissioned")

    def trials(law: str, k: int) -> list[float]:
        n = [data[f"trials_{law}_{s}"] for s in starts]
        return [float(np.median(x)) for x in n] + [float(np.mean(np.minimum(x, k))) for x in n]

    def pct(key: str) -> float:
        return 100 * float(np.mean(data[key]))

    k_paper, k_cautious = (int(k) for k in data["trials_k"])
    run = {
        "paper": trials("paper", k_paper),
        "cautious": trials("cautious", k_cautious),
        "first": [100 * float(np.mean(data["trials_paper_commissioned"] == 1))],
        "alarms": [pct("move_commissioned_healthy_flagged"),
                   float(len(data["move_commissioned_healthy_flagged"])),
                   pct("move_commissioned_loo_flagged")],
        **{key: [pct(f"{t}_{u}_fault{j}_flagged") for j in range(3)]
           for key, t, u in (("move", "move", "commissioned"), ("learnt", "move", "learnt"),
                             ("task", "task", "commissioned"))},
        "exact": list(data["exact_ceiling"][list(data["exact_ceiling_sites"]).index("1:m3")]
                      * [1.0, 100.0]),
    }  # fmt: skip
    faults = rf"friction ×2 {NUMBER} %, mass \+10 % {NUMBER} %, pivot stiffness −30 % {NUMBER} %"
    found = list(re.finditer(faults, text))
    med = (
        rf"median {NUMBER} from θ = 0, {NUMBER} with the prior of θ as learnt and {NUMBER} "
        rf"with the prior per unit of force \(mean {NUMBER}, {NUMBER} and {NUMBER}\)"
    )
    meds = list(re.finditer(med, text))
    shown = {
        "paper": meds[0] if meds else None,
        "cautious": meds[1] if len(meds) > 1 else None,
        "first": re.search(rf"within at trial 1: {NUMBER} %", text),
        "alarms": re.search(rf"false alarms {NUMBER} % of the {NUMBER} new healthy machines "
                            rf"and {NUMBER} % of the fleet's own", text),
        "move": found[0] if found else None,
        "learnt": found[1] if len(found) > 1 else None,
        "task": found[2] if len(found) > 2 else None,
        "exact": re.search(rf"δᵀΣ⁻¹δ = {NUMBER} against the spread of \d+ builds, which the "
                           rf"best test finds at {NUMBER} %", text),
    }  # fmt: skip
    return compare("docs/guide/fleet.md", shown, run)
