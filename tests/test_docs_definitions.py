"""Definitions in one place (issue 21): the outcome table of twostage/definitions.py is what the
simulation records, what the summaries label and what docs/campaigns.md and docs/concepts.md say.

The simulation's flags are checked against the definitions recomputed from each trial's own states
(the problem's area and target norms), independently of the record's derivation."""
from __future__ import annotations

from pathlib import Path

import pytest

import twostage as ts
from twostage.campaign.summary import format_summary
from twostage.config import registry
from twostage.definitions import DEFINITIONS, glossary, markdown_rows, outcome_flags, update_docs

ROOT = Path(__file__).resolve().parents[1]


def test_docs_are_generated_from_the_table():
    assert update_docs(ROOT, check=True) == [], "run: python -m twostage.definitions"
    campaigns = (ROOT / "docs/campaigns.md").read_text(encoding="utf-8")
    concepts = (ROOT / "docs/concepts.md").read_text(encoding="utf-8")
    for row in markdown_rows().split("\n"):
        assert row in campaigns
    assert glossary() in concepts
    # the old, wrong definition of success is gone
    assert "`proper_switch and target_reached` (false for an error row)" not in campaigns
    # the example table has every rate column of the summary, in its order
    head = next(line for line in campaigns.splitlines() if line.startswith("box   d2      trials"))
    assert head.split()[3:7] == [DEFINITIONS[k].label for k in ("success", "near_boundary", "proper_switch",
                                                                 "target_reached")]


@pytest.mark.parametrize("outside, proper, target", [(o, p, t) for o in (False, True) for p in (False, True)
                                                     for t in (False, True) if o or not p])
def test_outcome_flags(outside, proper, target):
    f = outcome_flags(switched_outside=outside, proper_switch=proper, target_reached=target)
    assert f["success"] is (outside and target) and f["near_boundary"] is (proper and target)
    assert set(f) == set(DEFINITIONS)


def test_records_follow_the_definitions():
    _, pr, _ = registry.build(ts.example("thesis-ch5"))
    factory = ts.make_controller_factory({"type": "nominal", "Ns": 19})
    margin = 1.5
    mc = ts.run_monte_carlo(pr, factory, ts.make_sampler("uniform", pr.W), 6, seed=3, switch_margin=margin)
    assert len(mc.records) == 6
    for r in mc.records:
        xs, xN = r.states[r.switch_step], r.states[-1]
        dist = pr.d_norm(xs) - pr.d1                         # |x_s,p|_{D_p} - d1
        outside = dist >= 0
        proper = 0 <= dist <= margin
        target = pr.target_norm(xN) <= pr.d2
        assert r.switched_outside == outside and r.proper_switch == proper and r.target_reached == target
        assert r.success == (outside and target) and r.near_boundary == (proper and target)
    rates = mc.summary
    n = len(mc.records)
    for name, d in DEFINITIONS.items():
        assert rates[d.rate] == pytest.approx(sum(getattr(r, name) for r in mc.records) / n)


def test_campaign_summary_columns_are_the_labels():
    total = {"finished": 2, "planned": 2, "success_rate": 1.0, "near_boundary_rate": 0.5, "proper_switch_rate": 0.5,
             "target_rate": 1.0, "errors": 0, "cost_median": 1.0, "solve_ms_median": 1.0}
    text = format_summary({"axes": [], "groups": [], "total": total})
    head, _, row = text.split("\n")
    assert head.split()[1:5] == ["success", "near+tgt", "proper", "target"]
    assert row.split()[2:6] == ["100.0%", "50.0%", "50.0%", "100.0%"]
