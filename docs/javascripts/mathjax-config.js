// MathJax 3 (vendored: javascripts/mathjax/tex-svg.js), configured before it loads.
// The pages' math comes from pymdownx.arithmatex (generic mode: \( \) and \[ \] inside
// elements of class "arithmatex"); the tutorials' from their notebook cells ($ and $$ in
// the Markdown that mkdocs-jupyter renders, whose elements are marked "notebook-math"
// below). Nothing else is typeset.
function markNotebookMath() {
  document
    .querySelectorAll(".jp-MarkdownOutput, .jp-MarkdownOutput *")
    .forEach((el) => el.classList.add("notebook-math"));
}

window.MathJax = {
  tex: {
    inlineMath: [["\\(", "\\)"], ["$", "$"]],
    displayMath: [["\\[", "\\]"], ["$$", "$$"]],
    processEscapes: true,
    processEnvironments: true,
  },
  options: {
    ignoreHtmlClass: ".*|",
    processHtmlClass: "arithmatex|notebook-math",
  },
  startup: {
    pageReady: () => {
      markNotebookMath();
      return MathJax.startup.defaultPageReady();
    },
  },
};

// Material's instant navigation replaces the page without reloading the scripts.
if (typeof document$ !== "undefined") {
  document$.subscribe(() => {
    if (window.MathJax && window.MathJax.typesetPromise) {
      markNotebookMath();
      MathJax.startup.output.clearCache();
      MathJax.typesetClear();
      MathJax.texReset();
      MathJax.typesetPromise();
    }
  });
}
