// MathJax 3 (vendored: javascripts/mathjax/tex-svg.js), configured before it loads.
// The pages' math comes from pymdownx.arithmatex (generic mode: \( \) and \[ \] inside
// elements of class "arithmatex"); the tutorials' from their notebook cells ($ and $$
// inside the rendered Markdown of mkdocs-jupyter). Nothing else is typeset.
window.MathJax = {
  tex: {
    inlineMath: [["\\(", "\\)"], ["$", "$"]],
    displayMath: [["\\[", "\\]"], ["$$", "$$"]],
    processEscapes: true,
    processEnvironments: true,
  },
  options: {
    ignoreHtmlClass: ".*|",
    processHtmlClass: "arithmatex|jp-MarkdownOutput|jp-RenderedMarkdown",
  },
};

// Material's instant navigation replaces the page without reloading the scripts.
if (typeof document$ !== "undefined") {
  document$.subscribe(() => {
    if (window.MathJax && window.MathJax.typesetPromise) {
      MathJax.startup.output.clearCache();
      MathJax.typesetClear();
      MathJax.texReset();
      MathJax.typesetPromise();
    }
  });
}
