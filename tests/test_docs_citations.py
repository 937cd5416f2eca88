"""The code, schemas and docs cite the repository's own docs/conventions.md (a clone has no ../shared), by
sections that exist there."""
from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SOURCES = [*ROOT.glob("core/**/*.py"), *ROOT.glob("plugins/**/*.py"), *ROOT.glob("schemas/*.json"),
           *ROOT.glob("procedures/**/*.yaml"), ROOT / "README.md", ROOT / "CONTRIBUTING.md", *ROOT.glob("docs/*.md")]


def test_citations_point_into_docs_conventions_and_its_sections_exist():
    headings = set(re.findall(r"^#+ §(\d+b?)\b", (ROOT / "docs" / "conventions.md").read_text(encoding="utf-8"), re.M))
    assert {str(n) for n in range(1, 11)} | {"8b"} <= headings
    cited = 0
    for path in SOURCES:
        text = path.read_text(encoding="utf-8")
        rel = path.relative_to(ROOT)
        assert "shared/spec" not in text, f"{rel} cites the shared spec's path, which a clone does not have"
        assert not re.search(r"conventions\.md,?\s+sections?\s+\d", text), f"{rel}: cite 'docs/conventions.md §N'"
        for first, last in re.findall(r"docs/conventions\.md §(\d+b?)(?:[–-](\d+))?", text):
            cited += 1
            for sec in [first] + ([str(n) for n in range(int(first) + 1, int(last) + 1)] if last else []):
                assert sec in headings, f"{rel} cites docs/conventions.md §{sec}, which has no such section"
    assert cited >= 20
