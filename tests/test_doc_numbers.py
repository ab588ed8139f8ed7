"""Figures in the README and the docs against the runs they come from: the claim counts and
the list of claims not reproduced against the snapshot's ``verdicts.csv``, the README's
headline table against the benchmarks page. Each check also runs on a copy with one figure
edited by hand, which it must reject. (The README's example and gantry figures are checked
where those runs happen: ``test_docs.py`` and ``test_examples.py``.)"""

from __future__ import annotations

from pathlib import Path

import pytest
from doc_numbers import (
    agrees,
    check_claim_counts,
    check_flexible,
    check_headline,
    check_not_reproduced,
    edited,
    verdicts,
)

from milc.experiments import Result, _html, _markdown_text, claims_summary
from milc.experiments._common import md_table

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")
REPRODUCTION = (ROOT / "docs" / "reproduction.md").read_text(encoding="utf-8")
REPORT = (ROOT / "docs" / "report" / "report.md").read_text(encoding="utf-8")
CSV = (ROOT / "docs" / "report" / "verdicts.csv").read_text(encoding="utf-8")
BENCHMARKS = (ROOT / "docs" / "benchmarks.md").read_text(encoding="utf-8")
PAGES = {"README.md": README, "docs/reproduction.md": REPRODUCTION}


def test_agrees_to_the_digits_shown():
    assert agrees("198", 198.4) and agrees("0.17", 0.1749) and agrees("5.01", 5.012)
    assert not agrees("200", 198.4) and not agrees("0.17", 0.176) and not agrees("5.0", 5.06)


def test_claim_counts_are_the_snapshots():
    assert check_claim_counts(PAGES, REPORT, CSV) == []


@pytest.mark.parametrize("page", sorted(PAGES))
def test_claim_counts_edited_by_hand_are_caught(page):
    vs = verdicts(CSV)
    ok = sum(v.reproduced for v in vs)
    shown = f"{ok} of {len(vs)} with"
    pages = dict(PAGES, **{page: edited(PAGES[page], shown, shown.replace(str(ok), str(ok + 1)))})
    (msg,) = check_claim_counts(pages, REPORT, CSV)
    assert page in msg and str(ok + 1) in msg
    paper = [v for v in vs if not v.experiment.startswith("extra_")]
    shown = f"of the paper's {len(paper)} claims"
    pages = dict(
        PAGES, **{page: edited(PAGES[page], shown, f"of the paper's {len(paper) + 7} claims")}
    )
    assert len(check_claim_counts(pages, REPORT, CSV)) == 1


def test_a_report_of_another_run_is_caught():
    flipped = CSV.replace(",True,", ",False,", 1)
    bad = check_claim_counts(PAGES, REPORT, flipped)
    assert any("report.md" in m for m in bad) and any("README.md" in m for m in bad)


def test_not_reproduced_list_names_every_claim_not_reproduced():
    assert check_not_reproduced(REPRODUCTION, CSV) == []
    dropped = edited(REPRODUCTION, "- `extra_zaxis`:", "- with the cogging on:")
    assert check_not_reproduced(dropped, CSV) == [
        "not reproduced in extra_zaxis: the page lists 0 claim(s), verdicts.csv has 1"
    ]


def test_readme_headline_figures_are_the_benchmarks_pages():
    assert check_headline(README, BENCHMARKS) == []
    for old, new in [("| 0.19 ms |", "| 0.18 ms |"), ("| 261× |", "| 216× |"),
                     ("2.9 M samples/s", "3.9 M samples/s")]:  # fmt: skip
        (msg,) = check_headline(edited(README, old, new), BENCHMARKS)
        assert new.strip("| ").split()[0].rstrip("×") in msg
    # … and a table of the page that falls behind the README is caught too
    stale = edited(
        BENCHMARKS, "| 0.67 ms | J prebuilt: 26.3 ms | 39×", "| 0.63 ms | J prebuilt: 35.6 ms | 56×"
    )
    assert len(check_headline(README, stale)) == 3


def test_report_escapes_generated_text():
    """Names such as m3*b32y and quotes stay as written: escaped in report.md, shown plainly
    in report.html."""
    text = "max deviation 0.09 % (m3*b32y), ['m3*b32z/Ky', 'I'] | a_b_c $x$ <i>"
    md = _markdown_text(text)
    assert "m3\\*b32y" in md and "\\|" in md and "\\$x\\$" in md and "\\<i\\>" in md
    page = _html([f"- {md}"])
    assert (
        "<li>max deviation 0.09 % (m3*b32y), ['m3*b32z/Ky', 'I'] | a_b_c $x$ &lt;i&gt;</li>" in page
    )
    assert "(m3\\*b32y)" in REPORT  # the snapshot was written so: verdicts, notes, tables
    assert "'m3\\*b32z/Ky'" in REPORT and "cos(2\\*pi\\*pos\\_z" in REPORT
    assert md_table(["term"], [["`m3*b32y`"], ["2*pi"]]).splitlines()[2:] == [
        "| `m3*b32y` |",
        "| 2\\*pi |",
    ]
    markdown_it = pytest.importorskip("markdown_it")  # the parser under the site's MyST
    rendered = markdown_it.MarkdownIt("commonmark").render(md)
    assert "<em>" not in rendered and "m3*b32y" in rendered and "a_b_c $x$ &lt;i&gt;" in rendered


def test_claims_summary_counts_the_papers_experiments_apart():
    vs = verdicts(CSV)
    r = Result("b1", "B.1", verdicts=vs[:2])
    assert claims_summary(r.verdicts) == "2 of 2 claims reproduced (2 of the paper's 2)"


def test_readme_flexible_axis_figures_are_the_snapshots():
    assert check_flexible(README, CSV) == []
    for old, new in [("within 0.2 %", "within 0.1 %"), ("stops at 468", "stops at 486"),
                     ("(polynomial: 1040", "(polynomial: 1400")]:  # fmt: skip
        assert len(check_flexible(edited(README, old, new), CSV)) == 1


FLEET = (ROOT / "docs" / "guide" / "fleet.md").read_text(encoding="utf-8")


def _fleet_data():
    import numpy as np

    path = ROOT / "docs" / "report" / "extra_fleet_prior" / "extra_fleet_prior.npz"
    with np.load(path) as d:
        return {k: d[k] for k in d.files}


def test_fleet_guide_figures_are_the_studys():
    from doc_numbers import check_fleet_prior

    assert check_fleet_prior(FLEET, _fleet_data()) == []


@pytest.mark.parametrize(
    ("old", "new"),
    [
        ("weighting: median 3 from", "weighting: median 1 from"),
        ("weighting: median 7 from", "weighting: median 6 from"),
        ("(mean 7, 2.3 and", "(mean 7, 2.4 and"),
        ("mass +10 % 67.5 %", "mass +10 % 90 %"),
        ("mass +10 % 12.5 %", "mass +10 % 15 %"),
        ("pivot stiffness −30 % 100 %", "pivot stiffness −30 % 90 %"),
        ("δᵀΣ⁻¹δ = 5.6 against", "δᵀΣ⁻¹δ = 6.6 against"),
        ("best test finds at 76 %", "best test finds at 86 %"),
    ],
)
def test_fleet_guide_figures_edited_by_hand_are_caught(old, new):
    from doc_numbers import check_fleet_prior

    assert len(check_fleet_prior(edited(FLEET, old, new), _fleet_data())) == 1
