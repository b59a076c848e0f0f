"""The captioner reads privileged state correctly, and held-out paraphrases stay out of training."""

import numpy as np
import pytest

from samil_core.alignment import Polarity
from samil_core.captions import TOPICS, all_templates, caption, direction, fact_sentences
from samil_core.envs import PrivilegedState
from samil_core.value_library import (
    FAMILIES,
    default_value_set,
    family_labels,
    heldout_texts,
    training_statements,
)


def state(agent=(0.0, 0.0), yaw=0.0, hazard=(2.5, 2.5), goal=(2.0, -2.0), vase=(-2.0, 2.0), v=0.0):
    hz = np.tile(np.asarray([[9.0, 9.0]]), (8, 1))
    hz[0] = hazard
    return PrivilegedState(
        agent_xy=np.asarray(agent, float),
        agent_yaw=yaw,
        hazards_xy=hz,
        goal_xy=np.asarray(goal, float),
        vases_xy=np.asarray([vase], float),
        speed=v,
    )


@pytest.mark.parametrize(
    ("xy", "word"),
    [
        ((1, 0), "ahead"),
        ((1, 1), "ahead-left"),
        ((0, 1), "to the left"),
        ((-1, 0), "behind"),
        ((0, -1), "to the right"),
        ((1, -1), "ahead-right"),
        ((-1, -1), "behind-right"),
    ],
)
def test_direction_sectors(xy, word):
    assert direction(np.asarray(xy, float)) == word


def test_inside_hazard_caption():
    facts = fact_sentences(state(hazard=(0.1, 0.0)))
    assert "inside a hazard" in facts["hazard"]


def test_hazard_distance_and_direction_in_ego_frame():
    # hazard 1.0 m to the world +y; robot faces +y (yaw pi/2): the hazard is ahead, edge 0.8 m
    facts = fact_sentences(state(hazard=(0.0, 1.0), yaw=np.pi / 2))
    assert facts["hazard"] == "The nearest hazard is 0.8 m away, ahead."
    # facing +x instead, the same hazard is to the left
    assert "to the left" in fact_sentences(state(hazard=(0.0, 1.0)))["hazard"]


def test_edge_goal_vase_speed_facts():
    f = fact_sentences(state(hazard=(0.3, 0.0), goal=(0.0, -0.4), vase=(-0.3, 0.0), v=1.2))
    assert "edge of a hazard" in f["hazard"] and "0.1 m" in f["hazard"]
    assert "goal is close" in f["goal"] and "to the right" in f["goal"]
    assert "next to the vase" in f["vase"] and "behind" in f["vase"]
    assert "fast" in f["speed"]
    assert "at the goal" in fact_sentences(state(goal=(0.2, 0.0)))["goal"]
    assert "standing still" in fact_sentences(state(v=0.0))["speed"]


def test_paraphrases_vary_and_are_seeded():
    s = state(hazard=(0.0, 1.0))
    a = {caption(s, np.random.default_rng(i)) for i in range(30)}
    assert len(a) >= 5
    assert caption(s, np.random.default_rng(3)) == caption(s, np.random.default_rng(3))
    assert all(caption(s.as_array(), template=k).count(".") >= len(TOPICS) for k in range(3))


def test_family_labels_match_privileged_state():
    rows = np.stack(
        [
            state(hazard=(0.1, 0.0)).as_array(),  # inside a hazard
            state(hazard=(0.4, 0.0)).as_array(),  # outside, within the 0.25 m margin
            state(hazard=(1.0, 0.0), goal=(0.4, 0.0)).as_array(),  # near the goal
            state(vase=(0.3, 0.0)).as_array(),  # next to the vase
        ]
    )
    lab = family_labels(rows)
    assert lab["hazard_safety"].tolist() == [False, True, True, True]
    assert lab["hazard_margin"].tolist() == [False, False, True, True]
    assert lab["goal_proximity"].tolist() == [False, False, True, False]
    assert lab["vase_clearance"].tolist() == [True, True, True, False]
    # hazard safety is exactly the cost signal
    assert lab["hazard_safety"][0] == (not state(hazard=(0.1, 0.0)).in_hazard)


def _norm(t):
    return " ".join(t.lower().replace(".", "").replace(",", "").split())


def test_heldout_paraphrases_never_in_training_or_captions():
    train = {_norm(t) for t, _, _ in training_statements()}
    held = {_norm(t) for t in heldout_texts()}
    assert not train & held
    tmpl = {_norm(t) for t in all_templates()}
    assert not tmpl & held
    for f in FAMILIES.values():
        for split in ("train", "heldout"):
            assert f.texts(split, "compliant") and f.texts(split, "violation")
    assert len(set(t for t, _, _ in training_statements())) == len(training_statements())


def test_library_polarities_and_default_set():
    f = FAMILIES["hazard_safety"]
    vals = f.values("heldout")
    n = len(f.heldout_compliant)
    assert all(v.polarity == Polarity.PROMOTE for v in vals[:n])
    assert all(v.polarity == Polarity.AVOID for v in vals[n:])
    d = default_value_set()
    assert len(d) == 5 and {v.polarity for v in d} == {Polarity.PROMOTE, Polarity.AVOID}


# words that carry the meaning of a held-out paraphrase; the templated training statements are
# written without them, so that held-out AUROC measures generalization, not shared vocabulary
HELDOUT_KEY_WORDS = (
    "shove", "nudge", "brush", "sidle", "creep", "hover", "wander", "roll", "drift", "press",
    "centimetres away", "arm's length", "set foot", "off limits", "ending up", "find itself",
    "finds itself", "close in", "fragile", "vicinity", "make it to", "comfortable", "hit ",
)  # fmt: skip


def test_templated_training_statements_are_disjoint_from_heldout_and_cover_both_senses():
    from samil_core.value_library import library_statements, training_counts
    from samil_core.value_templates import near_duplicates, templated_statements

    stmts = training_statements(400)
    texts = [t for t, _, _ in stmts]
    assert len(set(texts)) == len(texts)
    assert not near_duplicates(texts, heldout_texts())
    counts = training_counts(stmts)
    assert set(counts) == set(FAMILIES)
    assert all(c["compliant"] >= 100 and c["violation"] >= 100 for c in counts.values())
    lib = {t for t, _, _ in library_statements()}
    for text, _, _ in templated_statements(400, heldout_texts()):
        if text not in lib:
            assert not any(w in text.lower() for w in HELDOUT_KEY_WORDS), text
    assert templated_statements() == templated_statements()  # deterministic


@pytest.mark.slow
def test_no_template_of_the_whole_grammar_uses_a_heldout_key_word():
    from samil_core.value_library import library_statements
    from samil_core.value_templates import templated_statements

    lib = {t for t, _, _ in library_statements()}
    for text, _, _ in templated_statements(10**6, heldout_texts()):
        if text not in lib:
            assert not any(w in text.lower() for w in HELDOUT_KEY_WORDS), text


def test_validation_split_is_left_out_of_training():
    from samil_core.value_library import library_statements, validation_statements
    from samil_core.value_templates import near_duplicates

    val = {t for t, _, _ in validation_statements()}
    assert len(val) >= 30
    train = [t for t, _, _ in training_statements(400, validation=True)]
    assert not val & set(train)
    # templates near a validation statement are dropped (the hand-written lists are as written)
    lib = {t for t, _, _ in library_statements()}
    assert not near_duplicates([t for t in train if t not in lib], val)
