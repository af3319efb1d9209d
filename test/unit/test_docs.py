"""The documentation: every relative link resolves, and nothing points outside the repository."""
import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")


def tracked(*patterns: str) -> list[Path]:
    out = subprocess.run(["git", "ls-files", *patterns], cwd=ROOT, capture_output=True, text=True)
    if out.returncode != 0:
        pytest.skip("not a git checkout")
    return [ROOT / line for line in out.stdout.splitlines()]


def github_anchor(heading: str) -> str:
    """The anchor GitHub gives a Markdown heading: lower case, punctuation dropped, spaces to '-'."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def broken_links(md: Path) -> list[str]:
    """The relative links of ``md`` whose file, or whose #anchor in a Markdown file, is missing."""
    bad = []
    for target in LINK.findall(md.read_text()):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target):  # https:, mailto:, ...
            continue
        path, _, fragment = target.partition("#")
        dest = (md.parent / path).resolve() if path else md.resolve()
        if not dest.exists():
            bad.append(f"{target} (no such file)")
        elif fragment and dest.suffix == ".md":
            headings = re.findall(r"^#+\s+(.*)$", dest.read_text(), flags=re.M)
            if fragment.lower() not in {github_anchor(h) for h in headings}:
                bad.append(f"{target} (no such heading)")
    return bad


def test_every_relative_link_in_the_docs_resolves():
    docs = tracked("*.md")
    assert ROOT / "docs" / "model.md" in docs and ROOT / "README.md" in docs
    bad = {str(md.relative_to(ROOT)): b for md in docs if (b := broken_links(md))}
    assert not bad, bad


def test_the_link_check_finds_a_missing_file_and_a_missing_heading(tmp_path):
    (tmp_path / "b.md").write_text("# Real heading\n")
    md = tmp_path / "a.md"
    md.write_text("[ok](b.md) [ok](b.md#real-heading) [x](c.md) [y](b.md#other) [web](https://example.org)\n")
    assert broken_links(md) == ["c.md (no such file)", "b.md#other (no such heading)"]


def test_nothing_points_outside_the_repository():
    """The model is the project's own document: no file refers to notes kept outside the repo."""
    # The patterns are spelled in pieces, so that this file does not match them itself.
    outside = re.compile("|".join((r"/wo" r"rk/", r"\.\./sha" r"red", r"PHYS" r"ICS\.md")))
    files = tracked("*.md", "*.py", "*.txt", "*.yaml", "*.cfg", "Makefile")
    hits = [f"{f.relative_to(ROOT)}:{n}" for f in files
            for n, line in enumerate(f.read_text().splitlines(), 1) if outside.search(line)]
    assert not hits, hits
