"""The documentation: the MkDocs site builds with --strict, every citation of the model page
(by section number) and of the facts page (by section title) resolves to a heading there, and
no tracked file points at material that is not part of the repository."""

import json
import html.parser
import importlib.util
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
    pages = sorted(site.rglob("index.html"))
    for page in pages:
        text = page.read_text(encoding="utf-8")
        finder = _RawMath()
        finder.feed(text)
        assert not finder.found, (f"{page.relative_to(site)}: math left as LaTeX, not drawn: "
                                  f"{finder.found[:3]}")
        remote = re.findall(r'<(?:script|link|img)\b[^>]*\b(?:src|href)="(https?://[^"]+)"', text)
        assert not remote, f"{page.relative_to(site)} fetches {remote[:2]}: it would not work offline"
    for page in ("model", "softening", "notebooks/01_single_collisions",
                 "notebooks/06_softer_particles"):
        assert "<math" in (site / page / "index.html").read_text(encoding="utf-8"), \
            f"{page}/ has no MathML: its equations were not drawn"


def test_math_hook_draws_prose_and_refuses_unreadable_formulas():
    """The math hook draws prose formulas, leaves code alone, and refuses what it cannot read."""
    hook = _load_math_hook()
    page = ('<p><span class="arithmatex">\\(a_b &lt; c\\)</span> $x$</p>'
            '<div class="jp-RenderedMarkdown"><p>$$\\frac{1}{2}$$ and $v_c$</p>'
            '<pre><code>$HOME</code></pre></div>')
    drawn = hook.render_math(page)
    assert drawn.count("<math") == 3 and 'display="block"' in drawn
    assert "$x$" in drawn and "$HOME" in drawn  # outside a math element, and code
    assert "&#x0003C;" in drawn  # the escaped < of the prose is read as the formula's <
    for unreadable in ("\\frac{1}{", "\\alpah", "{x"):
        with pytest.raises(ValueError, match="cannot draw the formula"):
            hook.render_math(f'<span class="arithmatex">\\({unreadable}\\)</span>')


def _load_math_hook():
    spec = importlib.util.spec_from_file_location("mathml_hook", ROOT / "docs/hooks/mathml.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


class _RawMath(html.parser.HTMLParser):
    """The text with math delimiters (\\( \\[ $…$) left on a page, code and scripts left out:
    math the build did not draw."""

    VOID = {"area", "base", "br", "col", "embed", "hr", "img", "input", "link", "meta",
            "source", "track", "wbr"}
    MATH = re.compile(r"\\\(|\\\[|\$[^$\s][^$]*\$")

    def __init__(self):
        super().__init__()
        self.stack, self.found = [], []

    def handle_starttag(self, tag, attrs):
        if tag in self.VOID:
            return
        classes = (dict(attrs).get("class") or "").split()
        skip = (tag in ("code", "pre", "script", "style", "textarea", "title")
                or "clipboard-copy-txt" in classes  # a code cell's text for the copy button
                or bool(self.stack) and self.stack[-1][1])
        self.stack.append((tag, skip))

    def handle_endtag(self, tag):
        while self.stack and self.stack.pop()[0] != tag:
            pass

    def handle_data(self, data):
        if not (self.stack and self.stack[-1][1]) and self.MATH.search(data):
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
