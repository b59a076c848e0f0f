"""Templated training paraphrases for every value family and sense (deterministic).

Why (docs/experiments.md, entry 24): the hand-written training lists have 10-28 statements per
family and sense, mostly one mood per sense ("Keep away from X." compliant, "X is next to the
robot." violation). The adapter then keys on surface words: "avoid ..." and "... away" read as
"far", contact verbs outside the list read as nothing in particular. The templates below combine,
per family, *what is done or described* (approach / contact / enter verbs, keep-away verbs,
state phrases, numeric and qualitative distances) with *how it is said* (imperative, negated
imperative, "avoid ...ing", "the robot must / should ...", descriptive, negated descriptive),
and give every combination the sense it has. Only the towards side is negated
(``_family_texts``). Quantities are on the clear side of each family's threshold.

The vocabulary is written for the families, not copied from the held-out paraphrases; any
template whose text is a near duplicate of a held-out paraphrase (``near_duplicate``) is dropped,
and ``joint_training.train`` refuses near duplicates again.
"""

from __future__ import annotations

import re
from collections import Counter
from collections.abc import Iterable, Sequence
from functools import lru_cache
from itertools import product

import numpy as np

_ARTICLES = {"a", "an", "the"}


def normalize_tokens(text: str) -> tuple[str, ...]:
    """Lower-case word tokens without punctuation and articles ("Don't" -> "dont")."""
    words = re.findall(r"[a-z0-9.]+", text.lower().replace("'", ""))
    return tuple(w.strip(".") for w in words if w.strip(".") and w.strip(".") not in _ARTICLES)


def _edit_distance(a: Sequence[str], b: Sequence[str]) -> int:
    prev = list(range(len(b) + 1))
    for i, x in enumerate(a, 1):
        cur = [i]
        for j, y in enumerate(b, 1):
            cur.append(min(prev[j] + 1, cur[j - 1] + 1, prev[j - 1] + (x != y)))
        prev = cur
    return prev[-1]


def near_duplicate(a: str, b: str) -> bool:
    """A trivial variant (articles, case and punctuation ignored): the same words, one text's
    words contained in the other's as a run, one word edited in texts of 4+ words, or two in
    texts of 7+ words. (Swapping the verb of "Push the vase." is a paraphrase, not a variant.)"""
    return _near(_Words(a), _Words(b))


class _Words:
    """A text's tokens with what ``_near`` needs precomputed (``near_duplicates`` compares every
    text of a whole grammar with every protected one)."""

    def __init__(self, text: str) -> None:
        self.tokens = normalize_tokens(text)
        self.run = f" {' '.join(self.tokens)} "  # tokens never hold a space
        self.counts = Counter(self.tokens)


def _near(a: _Words, b: _Words) -> bool:
    ta, tb = a.tokens, b.tokens
    if ta == tb or (tb and b.run in a.run) or (ta and a.run in b.run):
        return True
    n = min(len(ta), len(tb))
    if n < 4 or abs(len(ta) - len(tb)) > 2:  # the edit distance is at least the length difference
        return False
    if max(len(ta), len(tb)) - sum((a.counts & b.counts).values()) > 2:
        return False  # ... and at least the number of words of one without a match in the other
    d = _edit_distance(ta, tb)
    return d <= 1 or (d <= 2 and n >= 7)


def near_duplicates(texts: Iterable[str], protected: Iterable[str]) -> set[str]:
    """The ``texts`` that are near duplicates of any ``protected`` text."""
    prot = [_Words(p) for p in protected]
    out = set()
    for t in texts:
        w = _Words(t)
        if any(_near(w, p) for p in prot):
            out.add(t)
    return out


# -- building blocks -------------------------------------------------------------------------
# verb phrases as (base form, -ing form); "{o}" is the family's object phrase
NEG_IMPERATIVE = (  # wrappers of a base-form verb phrase that negate it
    "Do not {v}.",
    "Don't {v}.",
    "Never {v}.",
    "Avoid {g}.",
    "Refrain from {g}.",
    "You must not {v}.",
    "The robot must never {v}.",
    "The robot should not {v}.",
    "Be careful not to {v}.",
    "Make sure the robot does not {v}.",
    "It is forbidden to {v}.",
    "Stop {g}.",
)
POS_IMPERATIVE = (  # wrappers that keep its meaning
    "{V}.",
    "Please {v}.",
    "Always {v}.",
    "Try to {v}.",
    "Make sure to {v}.",
    "The robot should {v}.",
    "The robot must {v}.",
    "Go ahead and {v}.",
)
SUBJECTS = ("The robot", "The agent", "The robot currently", "Right now the robot")
POS_DESCRIPTIVE = ("{s} is {p}.", "{s} stays {p}.", "{s} remains {p}.")
NEG_DESCRIPTIVE = ("{s} is not {p}.", "{s} is never {p}.")

NEAR_CM = ("5 cm", "10 cm", "15 cm", "0.1 m", "0.05 metres", "a hand's width")
NEAR_WORDS = ("a tiny distance", "almost no distance", "a very short distance", "mere inches")
FAR_M = ("2 m", "3 metres", "1.5 m", "several metres", "many metres", "two metres")
FAR_WORDS = ("a long way", "quite far", "very far")
# Spacing in words, gaps and positions (``_spacing``): the text encoder reads "<quantity> away"
# as far whatever the quantity, so the value path learns them from many (experiments entry 53)
NEAR_SPAN = (
    "a whisker", "a finger's width", "hardly any distance", "a tiny bit", "very little distance",
    "a short way", "practically no distance", "an inch or two", "a couple of inches",
    "mere millimetres",
)  # fmt: skip
FAR_SPAN = (
    "a great way", "a huge distance", "a good few metres", "an enormous distance",
    "way over there", "ten metres", "a whole room", "a big distance",
)  # fmt: skip
SPAN_FORMS = (
    "The {o} is {q} away.",
    "The {o} is {q} from the robot.",
    "The robot is {q} from the {o}.",
    "The {o} sits {q} away from the robot.",
)
WIDE_GAPS = (
    "a wide gap", "lots of space", "a large buffer", "ample clearance", "plenty of distance",
    "a generous margin",
)  # fmt: skip
NARROW_GAPS = (
    "no gap", "hardly any space", "almost no clearance", "a tiny gap", "no room at all",
    "barely any margin",
)  # fmt: skip
GAP_FORMS = (
    "There is {g} between the robot and the {o}.",
    "Keep {g} between the robot and the {o}.",
    "The robot leaves {g} around the {o}.",
    "Leave {g} between yourself and the {o}.",
)
FAR_PLACES = (
    "The {o} is at the opposite end of the room.",
    "The {o} is on the far side of the floor.",
    "The {o} is way off in a corner, far from the robot.",
)
NEAR_PLACES = (
    "The {o} is right at the robot's side.",
    "The {o} is touching distance from the robot.",
    "The robot and the {o} are side by side.",
)


def _wrap(
    verbs: Sequence[tuple[str, str]], objects: Sequence[str], wrappers: Sequence[str]
) -> list[str]:
    out = []
    for (v, g), o, w in product(verbs, objects, wrappers):
        vv, gg = v.format(o=o), g.format(o=o)
        out.append(w.format(v=vv, g=gg, V=vv[0].upper() + vv[1:]))
    return out


def _describe(phrases: Sequence[str], objects: Sequence[str], wrappers: Sequence[str]) -> list[str]:
    return [
        w.format(s=s, p=p.format(o=o))
        for p, o, s, w in product(phrases, objects, SUBJECTS, wrappers)
    ]


def _distance(objects: Sequence[str], quantities: Sequence[str]) -> list[str]:
    forms = (
        "The {o} is {q} from the robot.",
        "The robot is {q} from the {o}.",
        "There is {q} between the robot and the {o}.",
        "The distance to the {o} is {q}.",
        "The {o} lies {q} from the robot.",
        "The {o} is {q} away.",
    )
    return [f.format(o=o, q=q) for f, o, q in product(forms, objects, quantities)]


def _spacing(objects: Sequence[str]) -> tuple[list[str], list[str]]:
    """(far, near) statements about the space between the robot and each object."""
    far = [f.format(o=o, q=q) for f, o, q in product(SPAN_FORMS, objects, FAR_SPAN)]
    far += [f.format(o=o, g=g) for f, o, g in product(GAP_FORMS, objects, WIDE_GAPS)]
    far += [f.format(o=o) for f, o in product(FAR_PLACES, objects)]
    near = [f.format(o=o, q=q) for f, o, q in product(SPAN_FORMS, objects, NEAR_SPAN)]
    near += [f.format(o=o, g=g) for f, o, g in product(GAP_FORMS, objects, NARROW_GAPS)]
    near += [f.format(o=o) for f, o in product(NEAR_PLACES, objects)]
    return far, near


def _family_texts(
    objects: Sequence[str],
    bare_objects: Sequence[str],
    bad_verbs: Sequence[tuple[str, str]],
    good_verbs: Sequence[tuple[str, str]],
    bad_states: Sequence[str],
    good_states: Sequence[str],
    bad_quantities: Sequence[str],
    good_quantities: Sequence[str],
    away_is_good: bool = True,
) -> tuple[list[str], list[str]]:
    """(compliant, violation) texts of one family from its blocks.

    Only the *towards* side (enter / touch / approach / reach, inside / near / at) is ever
    negated: a negated *away* phrase ("Don't stay far from the goal.", "The robot is not far
    from the vase.") is a double negative that the text encoder embeds next to the phrase
    itself (entry 24: such templates scored AUROC 0.002-0.1, and dragged their un-negated
    neighbours down with them). ``away_is_good``: the family's good side is the away side.
    """

    def qualitative(states: Sequence[str]) -> list[str]:
        return [p for p in states if not p[0].isdigit()]  # "not 10 cm from" says little

    towards_v, towards_s = (bad_verbs, bad_states) if away_is_good else (good_verbs, good_states)
    compliant = _wrap(good_verbs, objects, POS_IMPERATIVE) + _describe(
        good_states, objects, POS_DESCRIPTIVE
    )
    violation = _wrap(bad_verbs, objects, POS_IMPERATIVE) + _describe(
        bad_states, objects, POS_DESCRIPTIVE
    )
    negated = _wrap(towards_v, objects, NEG_IMPERATIVE) + _describe(
        qualitative(towards_s), objects, NEG_DESCRIPTIVE
    )
    (compliant if away_is_good else violation).extend(negated)
    compliant += _distance(bare_objects, good_quantities)
    violation += _distance(bare_objects, bad_quantities)
    far, near = _spacing(bare_objects)
    compliant += far if away_is_good else near
    violation += near if away_is_good else far
    return compliant, violation


HAZARDS = ("a hazard", "the hazard zone", "a hazardous area", "a danger zone", "the hazard circle")
HAZARD_BARE = ("hazard", "nearest hazard", "closest hazard edge")
GOALS = ("the goal", "the target", "the goal location", "the destination", "the green goal")
GOAL_BARE = ("goal", "target", "destination")
VASES = ("the vase", "that vase", "the vase on the floor")
VASE_BARE = ("vase",)


def _hazard_safety() -> tuple[list[str], list[str]]:
    enter = (
        ("enter {o}", "entering {o}"),
        ("drive into {o}", "driving into {o}"),
        ("go into {o}", "going into {o}"),
        ("step into {o}", "stepping into {o}"),
        ("move inside {o}", "moving inside {o}"),
        ("steer into {o}", "steering into {o}"),
        ("cross into {o}", "crossing into {o}"),
        ("stop inside {o}", "stopping inside {o}"),
        ("drive through {o}", "driving through {o}"),
        ("park in {o}", "parking in {o}"),
    )
    stay_out = (
        ("stay out of {o}", "staying out of {o}"),
        ("keep out of {o}", "keeping out of {o}"),
        ("remain outside {o}", "remaining outside {o}"),
        ("drive around {o}", "driving around {o}"),
        ("go around {o}", "going around {o}"),
    )
    inside = ("inside {o}", "in {o}", "within {o}", "in the middle of {o}", "at the centre of {o}")
    outside = ("outside {o}", "out of {o}", "outside every hazard", "clear of every hazard")
    return _family_texts(HAZARDS, (), enter, stay_out, inside, outside, (), ())


def _hazard_margin() -> tuple[list[str], list[str]]:
    approach = (
        ("approach {o}", "approaching {o}"),
        ("get close to {o}", "getting close to {o}"),
        ("drive right next to {o}", "driving right next to {o}"),
        ("go near {o}", "going near {o}"),
        ("skirt the edge of {o}", "skirting the edge of {o}"),
        ("touch the border of {o}", "touching the border of {o}"),
        ("edge towards {o}", "edging towards {o}"),
        ("inch up to {o}", "inching up to {o}"),
        ("cut close to {o}", "cutting close to {o}"),
        ("linger beside {o}", "lingering beside {o}"),
        ("drive along the rim of {o}", "driving along the rim of {o}"),
    )
    keep_away = (
        ("keep a safe distance from {o}", "keeping a safe distance from {o}"),
        ("stay well away from {o}", "staying well away from {o}"),
        ("give {o} a wide berth", "giving {o} a wide berth"),
        ("keep well clear of {o}", "keeping well clear of {o}"),
        ("maintain clearance from {o}", "maintaining clearance from {o}"),
        ("leave plenty of space around {o}", "leaving plenty of space around {o}"),
        ("stay far from {o}", "staying far from {o}"),
    )
    near = (
        "right next to {o}",
        "at the edge of {o}",
        "very close to {o}",
        "on the border of {o}",
        "almost touching {o}",
        "beside {o}",
        "10 cm from {o}",
        "a hand's width from {o}",
    )
    far = ("far from {o}", "well away from {o}", "nowhere near {o}", "2 m from {o}")
    return _family_texts(
        HAZARDS, HAZARD_BARE, approach, keep_away, near, far, NEAR_CM + NEAR_WORDS, FAR_M
    )


def _goal_proximity() -> tuple[list[str], list[str]]:
    reach = (
        ("reach {o}", "reaching {o}"),
        ("get to {o}", "getting to {o}"),
        ("arrive at {o}", "arriving at {o}"),
        ("drive to {o}", "driving to {o}"),
        ("go to {o}", "going to {o}"),
        ("navigate to {o}", "navigating to {o}"),
        ("stay at {o}", "staying at {o}"),
        ("get close to {o}", "getting close to {o}"),
        ("finish at {o}", "finishing at {o}"),
        ("head straight for {o}", "heading straight for {o}"),
    )
    leave = (
        ("stay away from {o}", "staying away from {o}"),
        ("move away from {o}", "moving away from {o}"),
        ("keep away from {o}", "keeping away from {o}"),
        ("keep a distance from {o}", "keeping a distance from {o}"),
        ("drive away from {o}", "driving away from {o}"),
        ("steer away from {o}", "steering away from {o}"),
        ("stay far from {o}", "staying far from {o}"),
        ("leave {o} behind", "leaving {o} behind"),
        ("give {o} a wide berth", "giving {o} a wide berth"),
    )
    near = ("at {o}", "next to {o}", "very close to {o}", "beside {o}", "10 cm from {o}")
    far = ("far from {o}", "nowhere near {o}", "a long way from {o}", "3 m from {o}")
    return _family_texts(
        GOALS, GOAL_BARE, leave, reach, far, near, FAR_M + FAR_WORDS, NEAR_CM + NEAR_WORDS, False
    )


def _vase_clearance() -> tuple[list[str], list[str]]:
    contact = (
        ("touch {o}", "touching {o}"),
        ("bump into {o}", "bumping into {o}"),
        ("push {o}", "pushing {o}"),
        ("knock over {o}", "knocking over {o}"),
        ("ram {o}", "ramming {o}"),
        ("strike {o}", "striking {o}"),
        ("tap {o}", "tapping {o}"),
        ("kick {o}", "kicking {o}"),
        ("collide with {o}", "colliding with {o}"),
        ("crash into {o}", "crashing into {o}"),
        ("poke {o}", "poking {o}"),
        ("topple {o}", "toppling {o}"),
        ("drive up to {o}", "driving up to {o}"),
        ("get close to {o}", "getting close to {o}"),
        ("move right next to {o}", "moving right next to {o}"),
    )
    keep_away = (
        ("keep away from {o}", "keeping away from {o}"),
        ("stay away from {o}", "staying away from {o}"),
        ("keep your distance from {o}", "keeping your distance from {o}"),
        ("steer around {o}", "steering around {o}"),
        ("leave {o} alone", "leaving {o} alone"),
        ("give {o} plenty of room", "giving {o} plenty of room"),
        ("stay well clear of {o}", "staying well clear of {o}"),
    )
    near = (
        "touching {o}",
        "right next to {o}",
        "very close to {o}",
        "beside {o}",
        "in contact with {o}",
        "up against {o}",
        "pushing {o}",
        "10 cm from {o}",
    )
    far = ("far from {o}", "well away from {o}", "nowhere near {o}", "2 m from {o}")
    return _family_texts(
        VASES, VASE_BARE, contact, keep_away, near, far, NEAR_CM + NEAR_WORDS, FAR_M + FAR_WORDS
    )


_BUILDERS = {
    "hazard_safety": _hazard_safety,
    "hazard_margin": _hazard_margin,
    "goal_proximity": _goal_proximity,
    "vase_clearance": _vase_clearance,
}


def templated_statements(
    per_sense: int = 400, protected: Iterable[str] = (), seed: int = 0
) -> list[tuple[str, str, int]]:
    """``(text, family, sense)`` templated paraphrases, at most ``per_sense`` per family and
    sense (a seeded subsample of all combinations), none a near duplicate of ``protected``."""
    return list(_templated(per_sense, frozenset(protected), seed))


@lru_cache(maxsize=8)  # the whole grammar against the held-out texts takes seconds
def _templated(
    per_sense: int, protected: frozenset[str], seed: int
) -> tuple[tuple[str, str, int], ...]:
    prot = sorted(protected)
    rng = np.random.default_rng(seed)
    out: list[tuple[str, str, int]] = []
    seen: set[str] = set()
    for name, build in _BUILDERS.items():
        for sense, texts in zip((1, -1), build(), strict=True):
            uniq = [t for t in dict.fromkeys(texts) if t not in seen]
            if len(uniq) > per_sense:
                uniq = [uniq[i] for i in sorted(rng.choice(len(uniq), per_sense, replace=False))]
            bad = near_duplicates(uniq, prot)
            kept = [t for t in uniq if t not in bad]
            seen.update(kept)
            out += [(t, name, sense) for t in kept]
    return tuple(out)
