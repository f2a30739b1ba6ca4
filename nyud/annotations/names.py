"""Object-name normalisation: annotators' free text -> a vocabulary name and an instance.

LabelMe annotators type names such as ``"Cup2"``, ``"chairs"``, ``"TV"``, ``"person-1"`` or
``"office chair"``. The NYU labellers' names were reduced to a fixed vocabulary with a WordNet
synonym/homonym structure (thesis section 4.6); :func:`normalize_name` does the same against any
vocabulary (default: NYU V2's 894 names), in this order, stopping at the first hit:

1. split a trailing instance number: ``cup2``, ``cup 2``, ``cup_2``, ``cup-2``, ``cup#2``
   -> ``("cup", 2)`` (the number is the instance within the class);
2. clean: lower case, ``_`` -> space, runs of white space -> one space, trimmed;
3. ``exact``: the cleaned name is in the vocabulary;
4. ``synonym``: the synonym table (``data/synonyms.tsv``: variants, misspellings, WordNet-style
   synonyms) maps it to a vocabulary name;
5. ``plural``: a singular/plural form (``-s``, ``-es``, ``-ies``/``-y``, ``-ves``/``-f``) or the
   hyphen-free spelling is in the vocabulary (directly or via a synonym);
6. ``reduced``: dropping leading modifiers (``"red office chair"`` -> ``"office chair"`` ->
   ``"chair"``), the WordNet head-noun reduction, finds a name by rules 3-5;
7. otherwise ``unknown`` (the import report lists it; nothing is dropped silently).
"""

from __future__ import annotations

import re
from collections.abc import Collection
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources

#: instance suffix: a name part with at least one letter, optional separator, digits at the end
_INSTANCE = re.compile(r"^(?P<base>.*?[^\W\d].*?)[\s_#\-]*(?P<num>\d+)$")

RULES = ("exact", "synonym", "plural", "reduced", "unknown")


@dataclass(frozen=True)
class NameMatch:
    """The result of normalising one annotator name.

    Attributes
    ----------
    raw
        The name as written.
    cleaned
        Lower-cased, separator-normalised name without the instance number.
    name
        The vocabulary name it maps to, or ``None`` if unknown.
    instance
        The trailing instance number (``cup2`` -> 2), or ``None``.
    rule
        Which rule matched (:data:`RULES`).
    """

    raw: str
    cleaned: str
    name: str | None
    instance: int | None
    rule: str

    @property
    def known(self) -> bool:
        return self.name is not None


@lru_cache(maxsize=1)
def synonyms() -> dict[str, str]:
    """The synonym table ``{variant: NYU V2 name}`` (package data ``synonyms.tsv``)."""
    text = resources.files("nyud.annotations.data").joinpath("synonyms.tsv").read_text("utf-8")
    rows = [line.split("\t") for line in text.splitlines() if line and not line.startswith("#")]
    return {variant: name for variant, name in rows[1:]}


def split_instance(raw: str) -> tuple[str, int | None]:
    """``"cup2"`` -> ``("cup", 2)``; ``"cup"`` -> ``("cup", None)``; ``"8"`` -> ``("8", None)``."""
    text = raw.strip()
    match = _INSTANCE.match(text)
    if not match:
        return text, None
    return match.group("base").strip(), int(match.group("num"))


def clean(text: str) -> str:
    """Lower case, ``_`` -> space, white space collapsed and trimmed."""
    return " ".join(text.replace("_", " ").lower().split())


def _number_variants(word: str) -> list[str]:
    # singular and plural candidates of the last word of a name (English regular forms)
    forms = []
    if word.endswith("ies") and len(word) > 4:
        forms.append(word[:-3] + "y")
    if word.endswith("ves") and len(word) > 4:
        forms += [word[:-3] + "f", word[:-3] + "fe"]
    if word.endswith("es") and len(word) > 3:
        forms.append(word[:-2])
    if word.endswith("s") and not word.endswith("ss") and len(word) > 2:
        forms.append(word[:-1])
    if word.endswith("y") and len(word) > 2 and word[-2] not in "aeiou":
        forms.append(word[:-1] + "ies")
    if word.endswith(("s", "x", "z", "ch", "sh")):
        forms.append(word + "es")
    forms.append(word + "s")
    return forms


def _resolve(text: str, vocabulary: Collection[str]) -> tuple[str | None, str]:
    # rules 3-5 on one cleaned candidate
    if text in vocabulary:
        return text, "exact"
    table = synonyms()
    target = table.get(text)
    if target is not None and target in vocabulary:
        return target, "synonym"
    head, _, last = text.rpartition(" ")
    candidates = [(head + " " + form).strip() for form in _number_variants(last)]
    if "-" in text:
        candidates += [text.replace("-", " "), text.replace("-", "")]
    for candidate in candidates:
        if candidate in vocabulary:
            return candidate, "plural"
        target = table.get(candidate)
        if target is not None and target in vocabulary:
            return target, "plural"
    return None, "unknown"


def normalize_name(raw: str, vocabulary: Collection[str] | None = None) -> NameMatch:
    """Map an annotator's object name to a vocabulary name and an instance number.

    Parameters
    ----------
    raw
        The name as typed (e.g. a LabelMe ``<name>`` or a labelme JSON ``label``).
    vocabulary
        Names to map onto (default: the 894 NYU V2 names). Use a ``set`` for speed.

    Returns
    -------
    NameMatch
        ``name is None`` when no rule applies (``rule == "unknown"``).
    """
    if vocabulary is None:
        vocabulary = _nyu_names()
    base, instance = split_instance(raw)
    cleaned = clean(base)
    name, rule = _resolve(cleaned, vocabulary)
    if name is None:
        words = cleaned.split(" ")
        for start in range(1, len(words)):
            name, _ = _resolve(" ".join(words[start:]), vocabulary)
            if name is not None:
                rule = "reduced"
                break
    return NameMatch(raw=raw, cleaned=cleaned, name=name, instance=instance, rule=rule)


@lru_cache(maxsize=1)
def _nyu_names() -> frozenset[str]:
    from nyud.annotations.vocab import names

    return frozenset(names)
