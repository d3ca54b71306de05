"""The README and the docs stand alone: every relative link resolves inside the repository."""

import re

from support import REPO

LINK = re.compile(r"\]\(([^)#\s]+)[^)]*\)|`(\.\./[^`\s]+)`")


def local_links(text: str) -> list[str]:
    found = []
    for match in LINK.finditer(text):
        target = match.group(1) or match.group(2)
        if not re.match(r"[a-z]+://", target):
            found.append(target)
    return found


def test_readme_links_only_to_files_in_the_repository():
    for doc in [REPO / "README.md", *sorted((REPO / "docs").glob("*.md")), REPO / "firmware" / "README.md"]:
        text = doc.read_text()
        assert "../shared" not in text, f"{doc.name} points outside the repository"
        for target in local_links(text):
            path = (doc.parent / target).resolve()
            assert path.is_relative_to(REPO), f"{doc.name}: {target} is outside the repository"
            assert path.exists(), f"{doc.name}: {target} does not exist"


def test_readme_cites_the_paper_in_full():
    text = " ".join((REPO / "README.md").read_text().split())
    assert ("F. Pak, M. Mirzaei, S. Rafatnia, S. Salmani Pour Avval, \"Novel Observer-Based Input-Constrained"
            " Control of Nonlinear Second-Order Systems with Stability Analysis: Experiment on Lever Arm\"") in text
    assert "25 March 2024" in text
