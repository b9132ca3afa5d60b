"""The documentation: the MkDocs site builds with --strict, every citation of the model page
(by section number) and of the facts page (by section title) resolves to a heading there, and
no tracked file points at material that is not part of the repository."""

import json
import html.parser
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
TEXT_SUFFIXES = {".py", ".md", ".toml", ".ipynb"}

# A model citation: the page, then one or more section numbers, single or as ranges, e.g.
# "§3", "§2–§7, §10", "§1, §2, §5", "§7-§9".
MODEL_CITATION = re.compile(
    r"docs/model\.md\s*(§\s*\d+(?:\s*(?:[–—-]|,|and)\s*§\s*\d+)*)")
# A facts citation: the page, then one or more quoted section titles (a title may wrap a line).
FACTS_CITATION = re.compile(r"docs/facts\.md\s+('[^'\n]+(?:\n[^'\n]+)?'(?:\s*,\s*'[^'\n]+')*)")
QUOTED = re.compile(r"'([^']+)'")
# Files outside the repository that nothing in it may name (spelled in pieces, so that this
# file does not name them itself).
FOREIGN = re.compile(r"\b(?:" + "|".join(("PHYSICS", "NOTES", "DESIGN")) + r")\.md\b|\.\./"
                     + "shared" + r"|/work/" + "shared")


def tracked_text_files():
    """(path, text) of the tracked .py, .md, .toml and .ipynb files; a notebook's text is its
    cells' sources joined, so that a citation reads as in the notebook."""
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    listed = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, text=True,
                            check=True).stdout.split("\0")
    for name in listed:
        path = ROOT / name
        if path.suffix not in TEXT_SUFFIXES or not path.is_file():
            continue
        text = path.read_text(encoding="utf-8")
        if path.suffix == ".ipynb":
            text = "\n\n".join("".join(cell.get("source", ""))
                               for cell in json.loads(text).get("cells", []))
        yield name, text


def model_sections():
    """Section numbers N of the '## §N ...' headings of docs/model.md."""
    text = (DOCS / "model.md").read_text(encoding="utf-8")
    return {int(n) for n in re.findall(r"^## §(\d+)\b", text, flags=re.M)}


def facts_headings():
    text = (DOCS / "facts.md").read_text(encoding="utf-8")
    return [h.strip() for h in re.findall(r"^#{2,6}\s+(.+)$", text, flags=re.M)]


def cited_sections(spec: str):
    """The section numbers of "§2–§7, §10": each comma-separated part a number or a range."""
    numbers = set()
    for part in re.split(r"\s*(?:,|\band\b)\s*", spec):
        ends = [int(n) for n in re.findall(r"§\s*(\d+)", part)]
        if len(ends) == 2:
            if ends[0] > ends[1]:
                return None
            numbers.update(range(ends[0], ends[1] + 1))
        else:
            numbers.update(ends)
    return numbers


def line_of(text: str, index: int) -> int:
    return text.count("\n", 0, index) + 1


def test_site_builds_strictly(tmp_path):
    """`mkdocs build --strict`: every page, API directive, notebook, link and anchor resolves."""
    env = dict(os.environ, NO_MKDOCS_2_WARNING="1")
    site = tmp_path / "site"
    done = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir",
                           str(site)], cwd=ROOT, capture_output=True, text=True, env=env,
                          timeout=300)
    assert done.returncode == 0, f"mkdocs build --strict failed:\n{done.stdout}\n{done.stderr}"
    for page in ("model", "facts", "architecture", "api", "notebooks/01_single_collisions",
                 "notebooks/02_fluidized_bed"):
        assert (site / page / "index.html").is_file(), f"the site lacks {page}/"
    processed = re.search(r'processHtmlClass:\s*"([^"]+)"',
                          (ROOT / "docs" / "javascripts" / "mathjax.js").read_text()).group(1)
    for page in sorted(site.rglob("index.html")):
        finder = _MathOutside(processed)
        finder.feed(page.read_text(encoding="utf-8"))
        assert not finder.found, (f"{page.relative_to(site)}: math MathJax will not process "
                                  f"(outside class {processed!r}): {finder.found[:3]}")


class _MathOutside(html.parser.HTMLParser):
    """The text with math delimiters (\\( \\[ $…$) that lies in no element of a class
    MathJax processes (`processed`, its processHtmlClass), code and scripts left out."""

    VOID = {"area", "base", "br", "col", "embed", "hr", "img", "input", "link", "meta",
            "source", "track", "wbr"}
    MATH = re.compile(r"\\\(|\\\[|\$[^$\s][^$]*\$")

    def __init__(self, processed: str):
        super().__init__()
        self.processed, self.stack, self.found = re.compile(processed), [], []

    def handle_starttag(self, tag, attrs):
        if tag in self.VOID:
            return
        inside = bool(self.stack) and self.stack[-1][1]
        classes = (dict(attrs).get("class") or "").split()
        skip = (tag in ("code", "pre", "script", "style", "textarea")
                or "clipboard-copy-txt" in classes  # a code cell's text for the copy button
                or bool(self.stack) and self.stack[-1][2])
        self.stack.append((tag, inside or any(self.processed.fullmatch(c) for c in classes),
                           skip))

    def handle_endtag(self, tag):
        while self.stack and self.stack.pop()[0] != tag:
            pass

    def handle_data(self, data):
        if self.stack and not self.stack[-1][1] and not self.stack[-1][2] \
                and self.MATH.search(data):
            self.found.append(data.strip()[:80])


def test_every_notebook_is_on_the_site():
    """docs/notebooks/ holds a relative link to each notebook of notebooks/, and to nothing else."""
    notebooks = {p.name for p in (ROOT / "notebooks").glob("*.ipynb")}
    linked = {p.name: p for p in (DOCS / "notebooks").glob("*.ipynb")}
    assert set(linked) == notebooks
    for name, link in linked.items():
        assert link.is_symlink() and not Path(os.readlink(link)).is_absolute(), link
        assert link.resolve() == (ROOT / "notebooks" / name).resolve(), link


def test_citations_resolve():
    """Each model citation names existing '## §N' headings; each facts citation a heading that
    contains the quoted title."""
    sections = model_sections()
    assert sections == set(range(1, 11)), f"docs/model.md has §{sorted(sections)}"
    headings = [h.casefold() for h in facts_headings()]
    bad, seen = [], 0
    for name, text in tracked_text_files():
        for m in MODEL_CITATION.finditer(text):
            seen += 1
            cited = cited_sections(m.group(1))
            if cited is None or not cited <= sections:
                bad.append(f"{name}:{line_of(text, m.start())}: {m.group(0)!r}")
        for m in FACTS_CITATION.finditer(text):
            for title in QUOTED.findall(m.group(1)):
                seen += 1
                title = " ".join(title.split())
                if not any(title.casefold() in h for h in headings):
                    bad.append(f"{name}:{line_of(text, m.start())}: facts section {title!r}")
    assert seen > 0, "no citations found: is the pattern still right?"
    assert not bad, "citations without a matching heading:\n" + "\n".join(bad)


def test_nothing_names_material_outside_the_repository():
    bad = [f"{name}:{line_of(text, m.start())}: {m.group(0)!r}"
           for name, text in tracked_text_files() for m in FOREIGN.finditer(text)]
    assert not bad, "files name material that is not in the repository:\n" + "\n".join(bad)


def test_citation_patterns():
    """The patterns read the forms the code uses (the pages' paths are spelled in pieces here, so
    that these examples are not read as citations themselves)."""
    model, facts = "docs/model" + ".md", "docs/facts" + ".md"
    assert cited_sections(MODEL_CITATION.search(f"{model} §2–§7, §10):").group(1)) == \
        {2, 3, 4, 5, 6, 7, 10}
    assert cited_sections(MODEL_CITATION.search(f"({model} §1, §2, §5; x").group(1)) == {1, 2, 5}
    assert cited_sections(MODEL_CITATION.search(f"{model} §7-§9").group(1)) == {7, 8, 9}
    assert MODEL_CITATION.search(f"({model}; x") is None
    assert cited_sections("§9–§7") is None
    text = f"(x; {facts} 'Kernel\nspeed on XLA:CPU', 'LAMMPS as the CPU peer')."
    assert QUOTED.findall(FACTS_CITATION.search(text).group(1)) == [
        "Kernel\nspeed on XLA:CPU", "LAMMPS as the CPU peer"]
    assert FACTS_CITATION.search(f"{facts}: the double-where form") is None
    assert FOREIGN.search("see " + "NOTES" + ".md")
    assert not FOREIGN.search("RELEASE_" + "NOTES" + ".md")  # (spelled in parts: see the grep)


def test_no_control_characters_in_text():
    """A Python string that meant a TeX command ("\\alpha", "\\right") but lost its backslash to
    an escape (BEL, CR) renders as broken maths: no tracked text file holds such characters."""
    control = re.compile(r"[\x00-\x08\x0b-\x1f\x7f]")
    bad = [f"{name}:{line_of(text, m.start())}: {m.group(0)!r}"
           for name, text in tracked_text_files() for m in control.finditer(text)]
    assert not bad, "control characters in text files:\n" + "\n".join(bad)
