site_name: nashseek
site_description: Nash equilibrium seeking for games of second-order players without velocity measurement
docs_dir: docs
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
  palette:
    - scheme: default
      primary: indigo

markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

# MathJax is vendored (docs/javascripts/mathjax/): the site's math renders offline.
extra_javascript:
  - javascripts/mathjax-config.js
  - javascripts/mathjax/tex-svg.js

plugins:
  - search
  - mkdocs-jupyter:
      include: ["tutorials/*.py"]
      execute: true
      allow_errors: false
      include_source: true
      # the notebooks' own MathJax 2 from a CDN is not loaded: the site's vendored one
      # (extra_javascript) typesets their math
      custom_mathjax_url: "data:text/javascript,"
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            members_order: source
            heading_level: 2
            merge_init_into_class: true
            show_signature_annotations: true
            separate_signature: true
            filters: ["!^_"]

not_in_nav: |
  figures/
  javascripts/

nav:
  - Home: index.md
  - Tutorials:
      - The paper's example: tutorials/01_paper_example.py
      - Your own game: tutorials/02_your_own_game.py
      - Distributed laws and graphs: tutorials/03_distributed.py
      - Theorems against reality: tutorials/04_theorems.py
      - Tuning gains: tutorials/05_tuning.py
      - Noise, switching, saturation, sampling: tutorials/06_beyond.py
      - Batches and large networks: tutorials/07_batches.py
      - A law of your own, everywhere: tutorials/08_your_own_law.py
      - N-cluster games: tutorials/09_cluster_games.py
      - Model-free seeking: tutorials/10_model_free.py
      - Shared constraints: tutorials/11_shared_constraints.py
      - Mixed-order players: tutorials/12_mixed_order.py
      - Robot arms: tutorials/13_robot_arms.py
  - Guides:
      - Architecture: architecture.md
      - Extending: extending.md
      - Analysis: analysis.md
      - Robustness studies: studies.md
      - Communication: communication.md
      - Model-free seeking: model_free.md
      - Shared constraints: constraints.md
      - Players of mixed order: plants.md
      - Robot players: robots.md
      - Experiments from files: experiments.md
      - Performance: performance.md
      - Beyond one machine: distributed.md
      - Development: development.md
  - Reference:
      - Simulation: api/simulation.md
      - Games and graphs: api/games.md
      - Laws: api/laws.md
      - Signal models: api/models.md
      - Analysis: api/analysis.md
      - Plotting: api/plotting.md
      - Errors: api/errors.md
      - The paper in code: paper.md
      - How to cite: cite.md
      - Changelog: changelog.md
