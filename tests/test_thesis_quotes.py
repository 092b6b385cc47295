"""Every quote kept in visnav.thesis is verbatim in the thesis text, at the place it names.

The thesis text is not part of the repository: these tests run where it is found
(``visnav.thesis.THESIS_TEXT_PATHS`` or ``VISNAV_THESIS_TEXT``) and are skipped elsewhere.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

from visnav import thesis


def _thesis_text() -> str | None:
    here = Path(__file__).resolve().parents[1]
    candidates = [os.environ.get("VISNAV_THESIS_TEXT", "")] + [
        str((here / p).resolve()) if not Path(p).is_absolute() else p for p in thesis.THESIS_TEXT_PATHS]
    for c in candidates:
        if c and Path(c).is_file():
            return Path(c).read_text(encoding="utf-8")
    return None


TEXT = _thesis_text()
needs_text = pytest.mark.skipif(TEXT is None, reason="the thesis text is not on this machine")


def _sections(text: str) -> list[tuple[str, str]]:
    """(heading label, normalised body) per heading: the label is the section number
    ('4.1.3') or 'Abstract'."""
    out, label, body = [], "front", []
    for line in text.splitlines():
        if line.startswith("#"):
            out.append((label, thesis.normalise_text(" ".join(body))))
            head = line.strip("# *")
            m = re.match(r"\**\s*(\d+(?:\.\d+)*)", head)
            label = m.group(1) if m else ("Abstract" if "Abstract" in head else head)
            body = []
        else:
            body.append(line)
    out.append((label, thesis.normalise_text(" ".join(body))))
    # the front matter's lists repeat captions out of place
    return [(lab, b) for lab, b in out if not lab.startswith(("List of", "Table of", "front"))]


def _captions(text: str) -> dict[str, str]:
    """'Fig N' / 'Table N' -> the normalised caption paragraph."""
    caps = {}
    for line in text.splitlines():
        m = re.match(r"\s*(Figure|Table)[ ~]+(\d+),", line)
        if m:
            key = ("Fig " if m.group(1) == "Figure" else "Table ") + m.group(2)
            caps.setdefault(key, thesis.normalise_text(line.replace("~", " ")))
    return caps


@needs_text
def test_every_quote_is_verbatim_in_the_thesis():
    assert thesis.quotes_not_in(TEXT) == []


@needs_text
@pytest.mark.parametrize("name, where, quote", thesis.quotes())
def test_every_quote_is_at_the_place_it_names(name, where, quote):
    q = thesis.normalise_text(quote)
    sections = [label for label, body in _sections(TEXT) if q in body]
    captions = _captions(TEXT)
    for part in (p.strip() for p in where.split(",")):
        if part.startswith("eq"):
            continue
        if part.startswith(("Fig", "Table")):
            # a caption place: the quote is in that caption, or in the text that discusses it
            kind, num = part.split()
            named = re.compile(rf"\b{'Figures?' if kind == 'Fig' else 'Tables?'} (?:\d+ (?:and|through) )?{num}\b")
            ok = q in captions.get(part, "") or any(q in body and named.search(body) for _, body in _sections(TEXT))
        else:
            ok = part in sections
        assert ok, f"{name}: quote not found at {part!r} (found in sections {sections})"


def test_quote_check_finds_a_changed_quote():
    text = " ".join(q for _, _, q in thesis.quotes())
    assert thesis.quotes_not_in(text) == []
    assert thesis.quotes_not_in(text.replace("43.58", "43.6"))  # a changed number is caught
    assert thesis.normalise_text("a \n  b\tc") == "a b c"
