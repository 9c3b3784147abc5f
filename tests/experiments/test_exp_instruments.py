"""Questionnaire instruments: the files, the loader, rendering, scoring and Cronbach's alpha."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from experiments.data.instruments import (
    ALPHA_MIN_N,
    Instrument,
    bundled,
    get_instrument,
    load_instrument,
    reliability,
    score_questionnaire,
    subscale_table,
)
from experiments.data.schema import QUESTIONNAIRE_COLUMNS, InputError

ROOT = Path(__file__).resolve().parents[2]


def test_the_bundled_instruments_have_their_published_item_counts() -> None:
    b = bundled()
    assert set(b) == {"paper", "godspeed", "rosas", "nasa_tlx"}
    gs = b["godspeed"]
    assert [len(s.items) for s in gs.subscales] == [5, 6, 5, 5, 3]  # Bartneck et al. 2009, Godspeed I-V
    assert all(i.kind == "semantic" and i.scale.values() == [1, 2, 3, 4, 5] for i in gs.items())
    assert gs.item("godspeed_anthro_fake_natural").low == {"en": "Fake"}
    ro = b["rosas"]
    assert [s.id for s in ro.subscales] == ["rosas_warmth", "rosas_competence", "rosas_discomfort"]
    assert [len(s.items) for s in ro.subscales] == [6, 6, 6] and ro.items()[0].scale.values() == list(range(1, 10))
    tlx = b["nasa_tlx"]
    assert len(tlx.items()) == 6 and tlx.items()[0].scale.values() == list(range(0, 101, 5))
    perf = tlx.item("tlx_performance")
    assert (perf.low, perf.high, perf.reverse) == ({"en": "Perfect"}, {"en": "Failure"}, False)  # reverse-anchored, not reversed
    for ins in b.values():
        assert ins.sources and ins.languages == ["en"] and [m.language for m in ins.missing_languages] == ["ja"]


def test_the_paper_set_is_the_apps_default_questionnaire() -> None:
    app = json.loads((ROOT / "app" / "questionnaire_default.json").read_text(encoding="utf-8"))
    paper = bundled()["paper"]
    assert paper.instructions == {"en": app["intro"]} and paper.name == {"en": app["title"]}
    for want, got in zip(app["items"], paper.items(), strict=True):
        assert got.id == want["id"] and got.text == {"en": want["text"]} and got.required == want.get("required", True)
        if want["kind"] == "likert":
            assert got.scale.values() == list(range(1, want["scale"] + 1))
            assert (got.low, got.high) == ({"en": want["low_label"]}, {"en": want["high_label"]})
        else:
            assert got.kind == "text"


def test_rendering_gives_the_page_everything_in_order() -> None:
    r = bundled()["godspeed"].render("en")
    assert r.language == "en" and len(r.items) == 24
    first, sixth = r.items[0], r.items[5]
    assert (first.kind, first.low, first.high, first.values) == ("semantic", "Fake", "Natural", [1, 2, 3, 4, 5])
    assert first.instructions == "Please rate your impression of the robot on these scales:"
    assert sixth.section == "animacy" and sixth.instructions and r.items[6].instructions == ""
    assert r.items[-1].low == "Quiescent" and "emotional state" in r.items[-3].instructions
    tlx = bundled()["nasa_tlx"].render()
    assert tlx.items[0].label == "Mental Demand" and tlx.items[0].values[1] == 5 and tlx.items[0].help


def test_a_missing_language_is_refused_with_where_to_get_it() -> None:
    with pytest.raises(InputError, match="no 'ja' wording.*Haga"):
        bundled()["nasa_tlx"].render("ja")


def _fixture(tmp_path: Path, **change: object) -> Path:
    doc = {
        "id": "demo", "name": {"en": "Demo", "de": "DE-Demo"}, "languages": ["en", "de"], "instructions_published": False,
        "sources": [{"citation": "test fixture, not an instrument", "what": "nothing"}],
        "sections": [{"id": "s", "items": [
            {"id": "demo_a", "kind": "likert", "text": {"en": "A", "de": "DE-A"}, "scale": {"min": 1, "max": 5}},
            {"id": "demo_b", "kind": "likert", "text": {"en": "B", "de": "DE-B"}, "scale": {"min": 1, "max": 5}, "reverse": True},
            {"id": "demo_c", "kind": "slider", "text": {"en": "C", "de": "DE-C"}, "scale": {"min": 0, "max": 100, "step": 5}},
        ]}],
        "subscales": [{"id": "demo_ab", "name": {"en": "AB", "de": "DE-AB"}, "items": ["demo_a", "demo_b"]}],
    }  # fmt: skip
    doc.update(change)
    p = tmp_path / "demo.json"
    p.write_text(json.dumps(doc), encoding="utf-8")
    return p


def test_language_variants_render_per_language(tmp_path: Path) -> None:
    ins = load_instrument(_fixture(tmp_path))
    assert ins.render("de").items[1].text == "DE-B" and ins.render().items[1].text == "B"


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"languages": ["en"]}, "has languages"),  # a text has a language the file does not declare
        ({"subscales": [{"id": "x", "name": {"en": "X", "de": "X"}, "items": ["nope"]}]}, "unknown item 'nope'"),
        ({"sections": [{"id": "s", "items": [{"id": "t", "kind": "likert", "text": {"en": "T", "de": "T"}}]}]}, "needs a scale"),
        (
            {
                "sections": [
                    {
                        "id": "s",
                        "items": [{"id": "t", "kind": "likert", "text": {"en": "T", "de": "T"}, "scale": {"min": 0, "max": 10, "step": 3}}],
                    }
                ]
            },
            "not a grid",
        ),
        ({"unknown_key": 1}, "Extra inputs are not permitted"),
    ],
)
def test_bad_instrument_files_get_a_clear_message(tmp_path: Path, change: dict, message: str) -> None:
    with pytest.raises(InputError, match=message) as err:
        load_instrument(_fixture(tmp_path, **change))
    assert "demo.json" in str(err.value)


def test_get_instrument_by_name_or_path(tmp_path: Path) -> None:
    assert get_instrument("rosas").id == "rosas"
    assert get_instrument(str(_fixture(tmp_path))).id == "demo"
    with pytest.raises(InputError, match="unknown instrument 'godspeeed'"):
        get_instrument("godspeeed")


def _answers(rows: list[tuple]) -> pd.DataFrame:
    return pd.DataFrame(rows, columns=list(QUESTIONNAIRE_COLUMNS))


def test_scoring_reverses_reverse_keyed_items_and_adds_subscale_rows(tmp_path: Path) -> None:
    ins = load_instrument(_fixture(tmp_path))
    a = _answers(
        [
            ("P1", 1, "RW", "demo_a", "4"),
            ("P1", 1, "RW", "demo_b", "2"),
            ("P1", 1, "RW", "demo_c", "35"),
            ("P1", 2, "psi=0.01", "demo_a", "5"),
            ("P1", 2, "psi=0.01", "demo_c", "7"),  # demo_b missing, 7 is off the 5-grid
            ("P1", 2, "psi=0.01", "free", "hello"),
        ]
    )
    s = score_questionnaire(a, [ins])
    assert list(s.columns) == [*QUESTIONNAIRE_COLUMNS, "instrument", "row_type", "score"]
    items = s[s["row_type"] == "item"].set_index(["trial", "item"])
    assert items.loc[(1, "demo_b"), "score"] == 4.0  # 1 + 5 - 2
    assert items.loc[(1, "demo_c"), "score"] == 35.0 and math.isnan(items.loc[(2, "demo_c"), "score"])
    assert items.loc[(2, "free"), "instrument"] == "" and math.isnan(items.loc[(2, "free"), "score"])
    subs = s[s["row_type"] == "subscale"]
    assert list(subs["item"]) == ["demo_ab", "demo_ab"] and list(subs["trial"]) == [1, 2]
    assert subs["score"].iloc[0] == 4.0 and math.isnan(subs["score"].iloc[1])  # (4 + 4) / 2; incomplete -> empty
    assert list(s["row_type"]) == ["item"] * 3 + ["subscale"] + ["item"] * 3 + ["subscale"]  # each submission, then its scores
    again = score_questionnaire(s, [ins])  # a re-read export: subscale rows are recomputed, not doubled
    pd.testing.assert_frame_equal(again, s)


def test_godspeed_and_tlx_scores_are_the_published_means() -> None:
    gs, tlx = bundled()["godspeed"], bundled()["nasa_tlx"]
    rows = [("P1", 1, "RW", i.id, str(v)) for i, v in zip(gs.items(), [1, 2, 3, 4, 5] * 5)]
    rows += [("P1", 1, "RW", i.id, str(v)) for i, v in zip(tlx.items(), [10, 20, 30, 40, 50, 65])]
    subs = score_questionnaire(_answers(rows)).query("row_type == 'subscale'").set_index("item")["score"]
    assert subs["godspeed_anthropomorphism"] == pytest.approx(3.0)  # 1..5
    assert subs["godspeed_animacy"] == pytest.approx(np.mean([1, 2, 3, 4, 5, 1]))
    assert subs["godspeed_perceived_safety"] == pytest.approx(np.mean([2, 3, 4]))
    assert subs["tlx_raw"] == pytest.approx(np.mean([10, 20, 30, 40, 50, 65])) and subs["tlx_performance_score"] == 40


def _alpha_by_hand(x: np.ndarray) -> float:
    k = x.shape[1]
    return k / (k - 1) * (1 - x.var(axis=0, ddof=1).sum() / x.sum(axis=1).var(ddof=1))


def test_alpha_per_subscale_agrees_with_the_formula_and_warns_on_small_n() -> None:
    rng = np.random.default_rng(4)
    ro = bundled()["rosas"]
    rows, n = [], 40
    trait = rng.normal(0, 1, n)
    for p in range(n):
        for i in ro.items():
            v = int(np.clip(np.round(5 + 1.5 * trait[p] + rng.normal(0, 1.2)), 1, 9))
            rows.append((f"P{p}", 1, "RW", i.id, str(v)))
    scored = score_questionnaire(_answers(rows))
    rel = reliability(scored)
    warmth = rel["rosas_warmth"]
    wide = scored[scored["row_type"] == "item"].pivot_table(index="participant_id", columns="item", values="score")
    x = wide[ro.subscales[0].items].to_numpy()
    assert warmth["n"] == n and warmth["k"] == 6 and "warning" not in warmth
    assert warmth["alpha"] == pytest.approx(_alpha_by_hand(x), rel=1e-10)
    assert warmth["ci_low"] < warmth["alpha"] < warmth["ci_high"]
    few = reliability(score_questionnaire(_answers([r for r in rows if int(r[0][1:]) < 10])))
    assert few["rosas_warmth"]["n"] == 10 and f"< {ALPHA_MIN_N}" in few["rosas_warmth"]["warning"]
    tlx_rows = [("P1", 1, "RW", i.id, "50") for i in bundled()["nasa_tlx"].items()]
    tlx = reliability(score_questionnaire(_answers(tlx_rows)))
    assert tlx["tlx_effort_score"]["warning"].startswith("single item") and tlx["tlx_raw"]["alpha"] is None


def test_subscale_table_by_condition() -> None:
    gs = bundled()["godspeed"]
    rows = []
    for p, (cond, v) in enumerate([("RW", 2), ("RW", 4), ("psi=0.01", 5)]):
        rows += [(f"P{p}", 1, cond, i.id, str(v)) for i in gs.items()]
    t = subscale_table(score_questionnaire(_answers(rows)), ["psi=0.01", "RW"])
    assert t["godspeed_likeability"]["RW"] == {"n": 2, "mean": 3.0, "sd": pytest.approx(math.sqrt(2))}
    assert t["godspeed_likeability"]["psi=0.01"] == {"n": 1, "mean": 5.0, "sd": None}


def test_item_ids_are_unique_across_the_bundled_instruments() -> None:
    ids = [i.id for ins in bundled().values() for i in [*ins.items(), *ins.subscales]]
    assert len(ids) == len(set(ids))


def test_instrument_files_are_data_the_model_describes() -> None:
    schema = Instrument.model_json_schema()
    assert {"sections", "subscales", "languages", "sources"} <= set(schema["properties"])
