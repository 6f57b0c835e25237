"""The README is the manual and docs/ holds the rest: the README's length and opening commands,
the bundled cases and scenarios it names against the package's own lists, the docs index, the
module table against the package, and every relative link and image path in README.md and
docs/*.md resolving to a file in the repository. Reads text only (no environment, no compile)."""

from __future__ import annotations

import re
from pathlib import Path
from urllib.parse import unquote

import pytest

from ctc_gym import configs

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"
MAX_LINES = 350

# [text](target) and ![alt](target), the target up to a space (a title) or the closing parenthesis
LINK = re.compile(r"!?\[(?:[^\]\\]|\\.)*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
FENCE = re.compile(r"^```.*?^```", re.S | re.M)
NAME = re.compile(r"`([a-z][a-z0-9_]*)`")


def _text(path: Path) -> str:
    return path.read_text(encoding="utf-8")


def _prose(text: str) -> str:
    """The text without its fenced code blocks (a link inside code is not a link)."""
    return FENCE.sub("", text)


def _paragraph(text: str, marker: str) -> str:
    """The paragraph of ``text`` that starts with ``marker`` (up to the next blank line)."""
    paragraphs = [p for p in re.split(r"\n\s*\n", _prose(text)) if p.lstrip().startswith(marker)]
    assert len(paragraphs) == 1, f"README.md needs exactly one paragraph starting with {marker!r}"
    return paragraphs[0]


def _names_in(paragraph: str) -> set[str]:
    """The bare names in backticks (`paper`, `uav_saturated`), not paths, calls or commands."""
    return set(NAME.findall(paragraph))


def _doc_files() -> list[Path]:
    return sorted(DOCS.glob("*.md"))


def _links(path: Path) -> list[str]:
    return [m.group(1) for m in LINK.finditer(_prose(_text(path)))]


def _anchors(path: Path) -> set[str]:
    """The heading anchors of a Markdown page, as GitHub makes them (lower case, punctuation
    dropped, spaces to hyphens, a repeated heading numbered)."""
    seen: dict[str, int] = {}
    anchors = set()
    for heading in re.findall(r"^#{1,6}\s+(.*?)\s*#*\s*$", _prose(_text(path)), re.M):
        slug = re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")
        count = seen.get(slug, 0)
        seen[slug] = count + 1
        anchors.add(slug if count == 0 else f"{slug}-{count}")
    return anchors


def _is_relative(target: str) -> bool:
    return not re.match(r"^[a-zA-Z][a-zA-Z0-9+.-]*:", target) and not target.startswith(("#", "//"))


def test_readme_has_at_most_350_lines():
    lines = _text(README).splitlines()
    assert len(lines) <= MAX_LINES, f"README.md has {len(lines)} lines (at most {MAX_LINES})"


def test_readme_opens_with_the_main_job_and_the_tests():
    block = re.search(r"^```[^\n]*\n(.*?)^```", _text(README), re.S | re.M)
    assert block, "README.md has no fenced code block"
    commands = [line.split("#", 1)[0].strip() for line in block[1].splitlines()]
    commands = [c for c in commands if c]
    assert commands[:2] == ["bash scripts/main.sh", "bash .ci/run"], commands


def test_readme_names_exactly_the_bundled_cases():
    named = _names_in(_paragraph(_text(README), "**Bundled cases**"))
    assert named == set(configs.case_names()), (
        f"missing from the README: {sorted(set(configs.case_names()) - named)}; "
        f"not bundled: {sorted(named - set(configs.case_names()))}"
    )


def test_readme_names_exactly_the_bundled_scenarios():
    named = _names_in(_paragraph(_text(README), "**Scenarios**"))
    assert named == set(configs.scenario_names()), (
        f"missing from the README: {sorted(set(configs.scenario_names()) - named)}; "
        f"not bundled: {sorted(named - set(configs.scenario_names()))}"
    )


def _module_table_entries() -> set[str]:
    """The modules the README's module table names, as paths below ``ctc_gym/``: a bare file name
    after `envs/core.py` in the same cell (`envs/core.py`, `batch.py`) is in that file's folder."""
    entries: set[str] = set()
    for line in _text(README).splitlines():
        if not line.startswith("| `"):
            continue
        folder = ""
        for name in re.findall(r"`([^`]+)`", line.split("|")[1]):
            if name.endswith(".py") and "/" in name:
                folder = name.rpartition("/")[0] + "/"
                entries.add(name)
            elif name.endswith(".py"):
                entries.add(folder + name)
            else:
                entries.add(name)
    return entries


def test_readme_module_table_names_every_module():
    package = ROOT / "ctc_gym"
    files = [p.relative_to(package) for p in package.rglob("*.py")]
    # ctc_gym/configs/ is package data with an access module: the table names it as `configs/`
    modules = {f.as_posix() for f in files if not {"configs", "__pycache__"} & set(f.parts)}
    named = _module_table_entries()
    missing = sorted(modules - named)
    assert not missing, f"modules of ctc_gym/ not in the README's module table: {missing}"
    assert "configs/" in named, "the module table must name ctc_gym/configs/"


def test_every_docs_page_is_linked_from_the_index():
    index = DOCS / "README.md"
    assert index.is_file(), "docs/README.md (the index) is missing"
    targets = [unquote(t.split("#", 1)[0]) for t in _links(index) if _is_relative(t)]
    linked = {(index.parent / t).resolve() for t in targets}
    missing = [p.name for p in _doc_files() if p != index and p.resolve() not in linked]
    assert not missing, f"docs/README.md does not link: {missing}"


def test_readme_links_the_docs_index():
    assert "docs/README.md" in [t.split("#", 1)[0] for t in _links(README)]


@pytest.mark.parametrize("page", [README, *_doc_files()], ids=lambda p: p.relative_to(ROOT).as_posix())
def test_relative_links_and_images_resolve(page: Path):
    targets = [t for t in _links(page) if _is_relative(t)] + [t for t in _links(page) if t.startswith("#")]
    broken = []
    for target in targets:
        path, _, anchor = unquote(target).partition("#")
        resolved = (page.parent / path).resolve() if path else page.resolve()
        if not resolved.exists() or ROOT.resolve() not in (resolved, *resolved.parents):
            broken.append(target)
        elif anchor and resolved.suffix == ".md" and anchor not in _anchors(resolved):
            broken.append(target)
    assert not broken, f"{page.relative_to(ROOT)}: links to missing files or headings: {broken}"


def test_link_pattern_finds_links_and_images(tmp_path):
    # the checks above are only as good as the pattern: it must see both kinds, with titles
    page = tmp_path / "page.md"
    page.write_text(
        'See [a](a.md#x), ![fig](figures/f.png "title") and [web](https://example.org).\n'
        "```bash\n[not](a/link.md)\n```\n",
        encoding="utf-8",
    )
    assert _links(page) == ["a.md#x", "figures/f.png", "https://example.org"]
    assert [t for t in _links(page) if _is_relative(t)] == ["a.md#x", "figures/f.png"]


def test_anchors_follow_github(tmp_path):
    page = tmp_path / "page.md"
    page.write_text("# Title\n## The generalist: how it was made\n## Set-up\n## Set-up\n", encoding="utf-8")
    assert _anchors(page) == {"title", "the-generalist-how-it-was-made", "set-up", "set-up-1"}
