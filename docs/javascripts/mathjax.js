// MathJax 3 configuration: pymdownx.arithmatex (generic mode) writes \( \) inline and \[ \]
// display math into elements of class "arithmatex"; the notebook pages (mkdocs-jupyter) keep
// the notebooks' $ $ and $$ $$ inside their rendered Markdown cells ("jp-RenderedMarkdown") and
// their headings in the table of contents ("md-ellipsis").
// Only those elements are processed (tests/test_docs.py checks that every page's math is in one).
window.MathJax = {
  tex: {
    inlineMath: [["\\(", "\\)"], ["$", "$"]],
    displayMath: [["\\[", "\\]"], ["$$", "$$"]],
    processEscapes: true,
    processEnvironments: true
  },
  options: {
    ignoreHtmlClass: ".*|",
    processHtmlClass: "arithmatex|jp-RenderedMarkdown|md-ellipsis"
  }
};

// Re-typeset after Material's instant navigation swaps the page.
if (typeof document$ !== "undefined") {
  document$.subscribe(() => {
    if (window.MathJax && MathJax.typesetPromise) {
      MathJax.startup.output.clearCache();
      MathJax.typesetClear();
      MathJax.texReset();
      MathJax.typesetPromise();
    }
  });
}
