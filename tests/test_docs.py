"""The documents hold together and describe the product as it is.

* Every relative link in README.md, CHANGELOG.md and docs/*.md names a file or folder that exists,
  and every ``#anchor`` (in the same page or ``file.md#anchor``) names a heading of its target,
  slugged as GitHub does it (lower case; punctuation other than ``-`` and ``_`` dropped; spaces to
  ``-``; a repeated heading gets ``-1``, ``-2``, ...). Headings inside fenced code are not headings.
* README.md and docs/ contain none of the words of a work log (``HISTORY`` below): dates, "fifth
  pass", issue numbers, branch names, "this session", commit references, old-versus-new
  comparisons. History belongs in CHANGELOG.md (exempt from that check) and in commit messages.

Both checks run on any text as well (``link_problems``, ``history_problems``), so the tests below
also show that each one fails on a planted bad link, anchor and date.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from tests.conftest import REPO

#: Pages whose links are checked.
LINKED = sorted(
    [p for p in (REPO / "README.md", REPO / "CHANGELOG.md") if p.exists()]
    + list((REPO / "docs").glob("*.md"))
)
#: Pages that must read as a description of the product now (CHANGELOG.md is history by design).
CURRENT = [p for p in LINKED if p.name != "CHANGELOG.md"]

#: The wording of a work log, by kind (alternatives joined with "|"), matched case-insensitively on
#: every line, fenced code included. Each pattern is narrow enough to leave product words alone:
#: "passed", "bypass", "a Zenoh session", "the session's key", "issues" of a tracker, SHA-256 digests.
HISTORY: dict[str, list[str]] = {
    "date": [r"\b20\d\d-[01]\d-[0-3]\d\b"],
    "clock time of a measurement": [r"\b[0-2]?\d:[0-5]\d(-[0-2]?\d:[0-5]\d)? UTC\b"],
    "numbered or dated pass": [
        r"\b(first|second|third|fourth|fifth|sixth|seventh|earlier|previous|later|next|last) pass(es)?\b",
        r"\bthis pass\b",
    ],
    "issue number": [r"\bissues? \d+\b", r"(?<![\w&/])#\d+\b(?!-)"],
    "item of an issue": [r"\bitems? \d+\b"],
    "the issue itself": [
        r"\b(this|that) issue\b",
        r"\bthe issue('s|s')? (asks|says|measured|wants|targets?|numbers?|suggestion)\b",
        r"\bthe issue's\b",
    ],
    "work session": [
        r"\b(this|that|last|previous|earlier|next|later) session\b",
        r"\bthe session after\b",
        r"\bend of (the )?session\b",
        r"\bsessions? beside\b",
    ],
    "other people's jobs": [
        r"\bother (engineers|helpers|sessions)'?\b",
        r"\bhelpers?'s? (jobs|tests|benchmarks|running|installing)\b",
    ],
    "branch name": [r"\bh-(?!bridge\b|infinity\b)[a-z][a-z0-9]*\b"],
    "commit reference": [
        r"\bcommits? `?(?=[0-9]{0,11}[a-f])[0-9a-f]{7,12}\b",
        r"\b(at|in|until|since|of|main|before|after) `?(?=[0-9]{0,6}[a-f])[0-9a-f]{7}`?(?![0-9a-f])",
        r"\bmerged main\b",
    ],
    "then and now": [
        r"\b(previously|formerly|no longer|any ?more|since then|until now|today|yesterday|the same day)\b"
    ],
    "used to": [r"\b(used to be|we used to|it used to|was once|once was)\b"],
    "old and new code": [
        r"\b(old|previous|earlier) (code|tree|figures?|behaviou?r)\b",
        r"\bnew code\b",
        r"\b(before|after) (this|the) (change|work)\b",
    ],
    "an old number": [
        r"\bwas \d[\d,.]* ?(s|ms|µs|us|min|MB|GB|KiB|x)\b",
        r"\b(fell|dropped|rose|grew|went) from \d",
    ],
}
HISTORY_RE = [(name, re.compile("|".join(alternatives), re.I)) for name, alternatives in HISTORY.items()]

LINK = re.compile(r"(?<!!)\[(?:[^\[\]]|\[[^\]]*\])*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
IMAGE = re.compile(r"!\[[^\]]*\]\(\s*<?([^)\s>]+)>?")
HTML_ANCHOR = re.compile(r"<a\s+(?:name|id)=\"([^\"]+)\"", re.I)
FENCE = re.compile(r"^\s*(```|~~~)")
CODE_SPAN = re.compile(r"(`+).*?\1")


def prose_lines(text: str) -> list[tuple[int, str]]:
    """The lines outside fenced code, numbered from 1, with inline code spans blanked."""
    out, fenced = [], False
    for number, line in enumerate(text.splitlines(), 1):
        if FENCE.match(line):
            fenced = not fenced
            continue
        if not fenced:
            out.append((number, CODE_SPAN.sub("``", line)))
    return out


def slug(heading: str) -> str:
    """GitHub's anchor of a heading's text.

    >>> slug("WheelCommand (`P/N/cmd/wheels`)")
    'wheelcommand-pncmdwheels'
    >>> slug("Expectations: `expect:`")
    'expectations-expect'
    >>> slug("Under sweep: one stack, many runs")
    'under-sweep-one-stack-many-runs'
    """
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # a link's text only
    text = re.sub(r"<[^>]+>", "", text).strip().lower()  # inline HTML
    text = re.sub(r"[^\w\- ]", "", text)  # \w is Unicode-aware, like GitHub's \p{L}\p{M}\p{N}\p{Pc}
    return text.replace(" ", "-")


def anchors(text: str) -> set[str]:
    """Every anchor a page offers: its headings' slugs (repeats numbered) and ``<a name/id>``."""
    seen: dict[str, int] = {}
    out: set[str] = set()
    fenced = False
    for line in text.splitlines():
        if FENCE.match(line):
            fenced = not fenced
            continue
        if fenced:
            continue
        heading = re.match(r"^ {0,3}#{1,6}\s+(.*?)\s*#*\s*$", line)
        if heading:
            base = slug(heading.group(1))
            count = seen.get(base, 0)
            seen[base] = count + 1
            out.add(base if count == 0 else f"{base}-{count}")
        out.update(HTML_ANCHOR.findall(line))
    return out


def link_problems(page: Path, text: str | None = None) -> list[str]:
    """Each relative link or anchor of ``page`` (or of ``text`` as if it were ``page``) that does
    not resolve, as ``file:line: target: why``."""
    text = page.read_text() if text is None else text
    problems = []
    for number, line in prose_lines(text):
        for target in LINK.findall(line) + IMAGE.findall(line):
            if re.match(r"^[a-z][a-z0-9+.-]*:", target, re.I):  # https:, mailto:, ws:, ...
                continue
            path_part, _, anchor = target.partition("#")
            where = f"{page.relative_to(REPO)}:{number}: {target}"
            dest = (page.parent / path_part).resolve() if path_part else page
            if path_part and not dest.exists():
                shown = dest.relative_to(REPO) if dest.is_relative_to(REPO) else dest
                problems.append(f"{where}: no such file {shown}")
                continue
            if anchor:
                if dest.is_dir() or dest.suffix.lower() != ".md":
                    problems.append(f"{where}: an anchor into a file that is not Markdown")
                    continue
                offered = anchors(text if dest == page else dest.read_text())
                if anchor not in offered:
                    near = sorted(a for a in offered if anchor.split("-")[0] in a)[:5]
                    problems.append(f"{where}: no heading with the anchor #{anchor} (near: {near})")
    return problems


def history_problems(page: Path, text: str | None = None) -> list[str]:
    """Each line of ``page`` (or ``text``) with a work-log word, as ``file:line: kind: 'match'``."""
    text = page.read_text() if text is None else text
    problems = []
    for number, line in enumerate(text.splitlines(), 1):
        for name, pattern in HISTORY_RE:
            found = pattern.search(line)
            if found:
                where = f"{page.relative_to(REPO)}:{number}"
                problems.append(f"{where}: {name}: {found.group(0)!r} in {line.strip()[:100]!r}")
    return problems


def _id(page: Path) -> str:
    return str(page.relative_to(REPO))


def test_the_pages_are_found() -> None:
    names = {_id(p) for p in LINKED}
    assert {"README.md", "docs/README.md", "docs/planner.md", "docs/benchmarks.md"} <= names


@pytest.mark.parametrize("page", LINKED, ids=_id)
def test_every_relative_link_and_anchor_resolves(page: Path) -> None:
    assert link_problems(page) == []


@pytest.mark.parametrize("page", CURRENT, ids=_id)
def test_the_page_describes_the_product_without_history_words(page: Path) -> None:
    assert history_problems(page) == []


def test_the_docs_index_lists_every_page_and_readme_points_to_it() -> None:
    index = (REPO / "docs" / "README.md").read_text()
    listed = {t.partition("#")[0] for t in LINK.findall(index) if not re.match(r"^[a-z]+:", t)}
    pages = {p.name for p in (REPO / "docs").glob("*.md")} - {"README.md"}
    assert pages - listed == set()
    assert "docs/README.md" in {t.partition("#")[0] for t in LINK.findall((REPO / "README.md").read_text())}


def test_a_planted_bad_link_or_anchor_fails_the_link_check() -> None:
    page = REPO / "docs" / "planner.md"
    good = page.read_text()
    assert link_problems(page, good) == []
    assert len(link_problems(page, good + "\nSee [nothing](no-such-page.md).\n")) == 1
    assert len(link_problems(page, good + "\nSee [x](protocol.md#no-such-heading).\n")) == 1
    assert len(link_problems(page, good + "\nSee [x](#no-such-heading-here).\n")) == 1
    assert link_problems(page, good + "\nSee [x](protocol.md#minimal-controller) and [y](#model).\n") == []
    # A heading inside fenced code is not an anchor; a repeated heading gets -1.
    assert anchors("```\n# Not a heading\n```\n## A\n## A\n") == {"a", "a-1"}


@pytest.mark.parametrize(
    "line",
    [
        "Measured 2026-12-21 on this machine.",
        "### Cold queries, fifth pass",
        "the targets of issue 13 are met",
        "as the issue asks",
        "the issue's targets",
        "see #13 for the numbers",
        "as measured in the last session",
        "on branch h-planner",
        "at commit 16b7891 the loop",
        "the reason was 3.2 s before",
        "the old code took longer",
        "it no longer compiles",
        "measured 13:46-13:50 UTC",
    ],
)
def test_a_planted_history_word_fails_the_history_check(line: str) -> None:
    page = REPO / "docs" / "planner.md"
    assert len(history_problems(page, line)) >= 1


@pytest.mark.parametrize(
    "line",
    [
        "1,309 passed in 3:59; a run that passed, a bypass, the pass/fail column",
        "close the Zenoh session before exiting; every session of ours; the session's key prefix",
        "fig9a's `truth_sha256` is `b640702f8687df1a`; prefix 'turnpath-3f9a0c1d'",
        "odometry -> command round trip; known issues are listed below; the issue tracker",
        "an H-bridge motor driver; an H-infinity controller",
        "the first path is published; `turnpath-hil` itself",
    ],
)
def test_product_words_pass_the_history_check(line: str) -> None:
    assert history_problems(REPO / "docs" / "planner.md", line) == []
