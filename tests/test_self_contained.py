"""The product, its docs and its tests speak only of the product and point at nothing outside the repository.

No file refers to documents that are not in the repository, and none carries words about how the work
was organised; the method and the conventions are restated in docs/method.md and docs/conventions.md.
"""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCANNED = ("glovedrv", "docs", "tests", "README.md", "pyproject.toml")
FORBIDDEN = re.compile(r"\.\./shared|METHOD\.md|CONVENTIONS\.md|[Ii]ssue [0-9]|[Rr]ound [0-9]|helper-[0-9]")


def _files() -> list[Path]:
    out: list[Path] = []
    for name in SCANNED:
        p = ROOT / name
        if p.is_file():
            out.append(p)
        else:
            out.extend(f for f in sorted(p.rglob("*"))
                       if f.is_file() and "__pycache__" not in f.parts and f.suffix != ".pyc")
    return out


def test_no_file_points_outside_the_repository_or_speaks_of_process():
    files = _files()
    assert len(files) > 100 and ROOT / "docs" / "method.md" in files
    hits = []
    for f in files:
        for n, line in enumerate(f.read_bytes().decode("latin-1").splitlines(), 1):
            m = FORBIDDEN.search(line)
            if m:
                hits.append(f"{f.relative_to(ROOT)}:{n}: {m.group(0)!r} in {line.strip()[:100]}")
    assert not hits, "restate in docs/ and drop process words:\n" + "\n".join(hits)


def test_the_restated_documents_are_in_the_repository():
    for doc in ("method.md", "conventions.md", "protocol.md"):
        assert (ROOT / "docs" / doc).stat().st_size > 2000, doc
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert "docs/method.md" in readme and "docs/conventions.md" in readme
