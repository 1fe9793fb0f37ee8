"""A small offline part-of-speech tagger and lemmatiser for HumanML3D's ``word/POS`` tokens.

HumanML3D (Guo et al. 2022, ``text_process.py``) tags captions with spaCy's ``en_core_web_sm``:
hyphens are removed, tokens that are not purely alphabetic are dropped, and nouns and verbs are
written as their lemma (except "left"); tags are Universal POS (``NOUN VERB ADJ ADV ADP DET PRON
AUX PART CCONJ SCONJ NUM``). spaCy and its model are not available here and the export must stay
offline, so this module imitates that output for the plain English of motion descriptions:

1. a closed-class lexicon (determiners, pronouns, prepositions, conjunctions, auxiliaries),
2. a lexicon of motion verbs, body and scene nouns, adjectives and adverbs, with irregular forms,
3. suffix rules for unknown words (``-ly`` ADV, ``-ing``/``-ed`` VERB, otherwise NOUN),
4. one left-to-right pass that resolves noun/verb words by their neighbours ("a kick" NOUN,
   "he kicks" VERB; "left hand" ADJ, "turns left" ADV; "to walk" PART, "to the left" ADP).

It is right on the short sentences crowd workers write for motion clips (see the tests) and will
be wrong now and then on free prose; tools reading HumanML3D use the tags only as features.
Tokens are lower-cased (GloVe, which HumanML3D's evaluators look words up in, is lower-case).
"""

from __future__ import annotations

import re
from collections.abc import Sequence

_WORD = re.compile(r"[^\W\d_]+(?:'[^\W\d_]+)?")

DET = frozenset(
    "a an the this that these those his her their its my your our each every some any no "
    "another either neither all both".split()
)
PRON = frozenset(
    "he she it they him them someone somebody something anyone anybody anything everyone "
    "everybody everything nobody nothing himself herself itself themselves i me we us you who "
    "whom what which one".split()
)
ADP = frozenset(
    "in on at with to from into onto over under above below behind across through towards toward "
    "around along against about of for by before after between like near off out up down upon "
    "within without beside beneath past throughout via".split()
)
CCONJ = frozenset("and or but nor".split())
SCONJ = frozenset("while as if because until though although since than whilst whether".split())
AUX = frozenset(
    "is are was were be been being am has have had does do did will would can could should may "
    "might must shall".split()
)
NUM = frozenset(
    "one two three four five six seven eight nine ten eleven twelve thirteen fourteen fifteen "
    "twenty thirty forty fifty hundred thousand".split()
)
ADV = frozenset(
    "forward forwards backward backwards back away again then slowly quickly very too also once "
    "twice thrice still together clockwise counterclockwise anticlockwise straight upward upwards "
    "downward downwards ahead sideways here there now just almost around repeatedly briefly "
    "slightly rapidly gently fast quite really always never often sometimes finally first "
    "afterwards meanwhile instead rather further far outward inward inwards outwards aside "
    "apart overhead halfway".split()
)
ADJ = frozenset(
    "left right slow quick big small large high low long short other same whole several few many "
    "front upper lower wide full half second third last next circular little tiny huge light "
    "heavy hard soft strong weak tall good bad happy sad angry tired old young new different "
    "single double simple normal regular random small big both entire opposite vertical "
    "horizontal diagonal overhead sharp deep steady careful lazy brisk energetic".split()
)
# Motion verbs as lemmas (regular inflections are derived; irregular forms below).
VERB = frozenset(
    "walk run jog wave bow squat jump kick punch turn step move raise lift lower bend stretch sit "
    "stand lie crawl climb throw catch dance hop skip spin rotate swing shake nod clap reach pick "
    "put place push pull hold grab carry lean twist kneel fall stumble balance rise go come "
    "begin start stop continue take make look point touch sway extend cross shuffle march stomp "
    "sprint limp tiptoe wipe rub scratch drink eat play perform bounce slide roll flip swim "
    "strike hit block dodge duck lunge circle gesture greet salute bring keep get lay drop "
    "return repeat land open close pretend try seem appear use wait pause face shift tilt flap "
    "pace wander stroll trot gallop leap bounce crouch stoop hunch straighten curl flex wiggle "
    "rock tap stamp drag lean lean fold unfold spread wrap hug shrug scoop toss bat swat "
    "stagger hobble waddle skate ski box fight defend attack guard show imitate mimic act "
    "run bow celebrate cheer signal beckon motion warm exercise jumpjack do have".split()
)
NOUN = frozenset(
    "person man woman human figure body arm hand leg foot knee head shoulder hip waist elbow "
    "wrist finger toe chest torso side direction circle ground floor air step time ball object "
    "chair stairs stair place front kick punch jump wave turn bow squat motion movement "
    "position pose way line path distance angle degree spot rope box door wall table cup "
    "phone bottle stick sword bat club racket weapon opponent partner crowd audience dance "
    "exercise routine sequence gesture pace speed rhythm beat music thigh ankle heel palm fist "
    "neck face back eye ear mouth stomach belly lap tiptoe tiptoes boy girl child kid guy lady "
    "people actor dancer athlete player boxer runner walker jacket hat bag".split()
)
IRREGULAR_VERBS = {
    "ran": "run",
    "went": "go",
    "gone": "go",
    "goes": "go",
    "sat": "sit",
    "stood": "stand",
    "fell": "fall",
    "fallen": "fall",
    "threw": "throw",
    "thrown": "throw",
    "took": "take",
    "taken": "take",
    "caught": "catch",
    "held": "hold",
    "came": "come",
    "bent": "bend",
    "knelt": "kneel",
    "lay": "lie",
    "lain": "lie",
    "lying": "lie",
    "rose": "rise",
    "risen": "rise",
    "swung": "swing",
    "spun": "spin",
    "got": "get",
    "gotten": "get",
    "brought": "bring",
    "kept": "keep",
    "began": "begin",
    "begun": "begin",
    "did": "do",
    "done": "do",
    "does": "do",
    "made": "make",
    "swam": "swim",
    "struck": "strike",
    "leapt": "leap",
    "shook": "shake",
    "shaken": "shake",
    "laid": "lay",
    "has": "have",
    "had": "have",
    "fought": "fight",
    "dove": "dive",
    "slid": "slide",
    "stuck": "stick",
    "led": "lead",
    "left": "leave",
    "put": "put",
    "hit": "hit",
    "set": "set",
    "shut": "shut",
}
IRREGULAR_NOUNS = {
    "feet": "foot",
    "men": "man",
    "women": "woman",
    "people": "person",
    "children": "child",
    "teeth": "tooth",
    "knives": "knife",
    "halves": "half",
    "selves": "self",
}


def _plural_candidates(word: str) -> list[str]:
    """Possible singulars / base forms of a regular -s, -es or -ies form, likeliest first."""
    if len(word) <= 3 or not word.endswith("s") or word.endswith("ss"):
        return []
    if word.endswith("ies"):
        return [word[:-3] + "y", word[:-1]]
    if word.endswith(("ches", "shes", "sses", "xes", "zes", "oes")):
        return [word[:-2], word[:-1]]
    return [word[:-1], word[:-2]] if word.endswith("es") else [word[:-1]]


def _inflection_candidates(word: str) -> list[str]:
    """Possible base forms of a regular -s / -ed / -ing verb form, likeliest first."""
    out = _plural_candidates(word)
    for suffix in ("ing", "ed"):
        if word.endswith(suffix) and len(word) > len(suffix) + 1:
            stem = word[: -len(suffix)]
            if suffix == "ed" and stem.endswith("i"):
                out.append(stem[:-1] + "y")  # tried -> try
            if len(stem) > 2 and stem[-1] == stem[-2] and stem[-1] not in "lsz":
                out.append(stem[:-1])  # stepped -> step, running -> run
            out += [stem, stem + "e"]
    return out


def _lemma(word: str, pos: str) -> str:
    """The lemma HumanML3D writes for a noun or verb; other words stay as they are."""
    if pos == "VERB":
        if word in VERB:
            return word
        if word in IRREGULAR_VERBS:
            return IRREGULAR_VERBS[word]
        candidates = _inflection_candidates(word)
        for candidate in candidates:
            if candidate in VERB:
                return candidate
        return _guess_base(word, candidates)
    if pos == "NOUN":
        if word in IRREGULAR_NOUNS:
            return IRREGULAR_NOUNS[word]
        if word in NOUN or word.endswith(("us", "is")):
            return word
        candidates = _plural_candidates(word)
        for candidate in candidates:
            if candidate in NOUN:
                return candidate
        return candidates[0] if candidates else word
    return word


def _guess_base(word: str, candidates: Sequence[str]) -> str:
    """An unknown verb's base form: undo -ing/-ed/-s with the commonest English spelling rules."""
    if word.endswith(("ing", "ed")):
        stem = word[:-3] if word.endswith("ing") else word[:-2]
        if len(stem) > 2 and stem[-1] == stem[-2] and stem[-1] not in "lsz":
            return stem[:-1]
        # A stem ending consonant-vowel-consonant usually lost a silent e ("glid(e)ing").
        if len(stem) >= 3 and _cvc(stem) and stem[-1] not in "wxy":
            return stem + "e"
        return stem
    return candidates[0] if candidates else word


def _cvc(stem: str) -> bool:
    vowels = "aeiou"
    return stem[-1] not in vowels and stem[-2] in vowels and stem[-3] not in vowels


def _is_verb_form(word: str) -> bool:
    if word in VERB or word in IRREGULAR_VERBS:
        return True
    return any(c in VERB for c in _inflection_candidates(word))


def _is_noun_form(word: str) -> bool:
    if word in NOUN or word in IRREGULAR_NOUNS:
        return True
    return any(c in NOUN for c in _plural_candidates(word))


def words_of(sentence: str) -> list[str]:
    """HumanML3D's token filter: hyphens removed, alphabetic words only, clitics dropped."""
    words = []
    for token in _WORD.findall(sentence.replace("-", "").lower()):
        base, _, clitic = token.partition("'")
        if clitic == "t" and base.endswith("n"):  # don't -> do (+ n't), can't -> ca (spaCy)
            base = {"can": "can", "won": "will"}.get(base, base[:-1])
        if base:
            words.append(base)
    return words


def tag(words: Sequence[str]) -> list[tuple[str, str]]:
    """(token, Universal POS) per word, nouns and verbs as lemmas.

    Parameters
    ----------
    words : sequence of str, length n
        Lower-case alphabetic words (``words_of``).

    Returns
    -------
    list of (str, str), length n
    """
    tags: list[str] = []
    for i, word in enumerate(words):
        previous = tags[-1] if tags else None
        following = words[i + 1] if i + 1 < len(words) else None
        tags.append(_tag_one(word, previous, following))
    return [
        (word if word == "left" else _lemma(word, pos), pos)
        for word, pos in zip(words, tags, strict=True)
    ]


def _starts_noun_phrase(word: str | None) -> bool:
    if word is None:
        return False
    return word in DET or word in NUM or word in ADJ or _is_noun_form(word) or word in PRON


def _tag_one(word: str, previous: str | None, following: str | None) -> str:
    after_determiner = previous in {"DET", "ADJ", "NUM"}
    if word in ("left", "right"):
        if previous == "DET" and not _is_noun_form(following or ""):
            return "NOUN"  # "to the left"
        return "ADJ" if following is not None and _is_noun_form(following) else "ADV"
    if word == "back":
        return "NOUN" if after_determiner else "ADV"
    if word == "to":
        return "PART" if following is not None and following in VERB else "ADP"
    if word == "that":
        return "DET" if following is not None and _is_noun_form(following) else "PRON"
    if word in {"one"}:
        return "NUM" if following is not None and _is_noun_form(following) else "PRON"
    if word in {"do", "does", "did", "have", "has", "had"}:
        # A main verb unless another verb (or "not") follows: "does a kick" vs "does not move".
        if following is not None and (_is_verb_form(following) or following in {"not", "n"}):
            return "AUX"
        return "VERB"
    if word in AUX:
        return "AUX"
    if word in DET:
        return "DET"
    if word in PRON:
        return "PRON"
    if word in CCONJ:
        return "CCONJ"
    if word in SCONJ and not (word in ADP and _starts_noun_phrase(following)):
        return "SCONJ"
    if word in {"up", "down", "out", "off"}:
        return "ADP"  # spaCy's RP particle ("stands up") maps to ADP as the preposition does
    if word in {"around", "over", "along", "across", "behind", "about"}:
        return "ADP" if _starts_noun_phrase(following) else "ADV"
    if word in ADP:
        return "ADP"
    if word in NUM:
        return "NUM"
    if word == "not":
        return "PART"
    verb, noun = _is_verb_form(word), _is_noun_form(word)
    if verb and noun:
        if after_determiner or previous == "ADP":
            return "NOUN"
        return "VERB"
    if verb:
        if after_determiner and not word.endswith(("ing", "ed")):
            return "NOUN"
        if after_determiner and word.endswith("ing") and following is None:
            return "NOUN"
        return "VERB"
    if noun:
        return "NOUN"
    if word in ADV and word in ADJ:  # "runs fast" / "a fast walk"
        return "ADJ" if after_determiner or _is_noun_form(following or "") else "ADV"
    if word in ADV:
        return "ADV"
    if word in ADJ:
        return "ADJ"
    if word.endswith("ly") and len(word) > 3:
        return "ADV"
    if word.endswith(("ing", "ed")) and len(word) > 4 and not after_determiner:
        return "VERB"
    if word.endswith(("ful", "ous", "ive", "able", "ible", "ish", "less")) and len(word) > 5:
        return "ADJ"
    if word.endswith("s") and previous in {"PRON", "NOUN", "CCONJ"}:
        return "VERB"  # "he glides", "and glides": a third-person verb after its subject
    return "NOUN"


def humanml3d_tokens(sentence: str) -> str:
    """The second field of a HumanML3D text line: ``word/POS`` pairs joined by spaces."""
    return " ".join(f"{word}/{pos}" for word, pos in tag(words_of(sentence)))
