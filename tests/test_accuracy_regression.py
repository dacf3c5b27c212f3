"""The README's accuracy figures hold: its regression-subset table is re-measured here.

``bench/accuracy.py --quick --skeleton ours --fit --json`` runs the test split's quick subset
(the product's own ``run_frame`` with the body fit; 6 generator frames, 3 MakeHuman, 3
CesiumMan) and the README's table between the ``accuracy-regression`` markers must agree with
it within the margin stated there: a change that makes the answer worse fails here, and so does
a README that was not updated after a change that made it better. The mesh families read
``../shared/data``; without it only the generator's row is checked.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
GROUPS = ("clean7", "noise7", "cams4")
FAMILY_ROWS = {"generator": "generator", "MakeHuman": "makehuman", "CesiumMan": "cesiumman"}


def readme_table() -> tuple[dict[str, dict[str, float]], float, float]:
    """{family: {group or "mean": mm}} and the margin (relative, absolute mm) the README states."""
    text = README.read_text(encoding="utf-8")
    m = re.search(r"<!-- accuracy-regression -->(.*?)<!-- /accuracy-regression -->", text, re.S)
    assert m, "README.md lost its accuracy-regression table"
    block = m.group(1)
    margin = re.search(r"within (\d+)% \+ (\d+(?:\.\d+)?) mm", block)
    assert margin, "the table must state its margin as 'within N% + M mm'"
    rel, absolute = float(margin.group(1)) / 100.0, float(margin.group(2))
    out: dict[str, dict[str, float]] = {}
    for line in block.splitlines():
        cells = [c.strip().strip("*") for c in line.strip().strip("|").split("|")]
        if cells and cells[0] in FAMILY_ROWS and len(cells) == 5:
            out[FAMILY_ROWS[cells[0]]] = dict(
                zip((*GROUPS, "mean"), (float(c) for c in cells[1:]), strict=True)
            )
    assert "generator" in out, "the table has no generator row"
    return out, rel, absolute


def test_readme_table_parses_and_means_add_up():
    table, rel, absolute = readme_table()
    assert 0 < rel <= 0.5 and 0 < absolute <= 20  # a margin that can still fail
    for fam, row in table.items():
        assert row["mean"] == pytest.approx(sum(row[g] for g in GROUPS) / 3, abs=0.11), fam


@pytest.fixture(scope="module")
def measured(tmp_path_factory) -> dict:
    out = tmp_path_factory.mktemp("acc") / "quick.json"
    r = subprocess.run(
        [
            sys.executable, str(ROOT / "bench" / "accuracy.py"), "--quick", "--skeleton", "ours",
            "--fit", "--json", str(out),
        ],
        cwd=ROOT, capture_output=True, text=True, timeout=900,
    )  # fmt: skip
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-4000:]
    return json.loads(out.read_text())


@pytest.mark.parametrize("family", tuple(FAMILY_ROWS.values()))
def test_quick_subset_agrees_with_the_readme(measured, family):
    table, rel, absolute = readme_table()
    if family not in measured:
        pytest.skip(f"{family}: its data is not in ../shared/data")
    assert family in table, f"README's table has no row for {family}"
    groups = measured[family]["groups"]
    assert set(GROUPS) <= set(groups)
    for g in GROUPS:
        assert groups[g]["all15"] == 1.0, (family, g)  # 15 joints on every frame
    got = {g: groups[g]["est"] for g in GROUPS}
    got["mean"] = sum(got.values()) / 3
    want = table[family]
    # the family's mean both ways (worse fails; better means the README is stale) ...
    lo, hi = want["mean"] * (1 - rel) - absolute, want["mean"] * (1 + rel) + absolute
    assert lo <= got["mean"] <= hi, f"{family}: measured {got}, README {want}"
    # ... and no group worse than its figure by more than the margin
    for g in GROUPS:
        assert got[g] <= want[g] * (1 + rel) + absolute, f"{family} {g}: {got[g]} > {want[g]}"
