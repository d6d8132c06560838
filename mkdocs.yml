site_name: pinadapt
site_description: Model-based and adaptive control of robot manipulators on Pinocchio
repo_name: pinadapt
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  font: false
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.superfences
  - pymdownx.highlight
extra_javascript:
  - javascripts/mathjax.js
  - https://cdn.jsdelivr.net/npm/mathjax@3/es5/tex-mml-chtml.js
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_signature_annotations: true
            separate_signature: true
            heading_level: 2
            members_order: source
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
nav:
  - Home: index.md
  - Reproducing the paper: paper.md
  - Table 1: table1.md
  - Table 1 summary: table1_summary.md
  - The PUMA model: model.md
  - Studies:
      - PD computed torque: pd.md
      - The paper's adaptive controller: adaptive.md
      - adaptive-residual: residual.md
      - Controllers in the real loop: real_loop_controllers.md
      - Any arm: arms.md
      - Reliability: reliability.md
      - Limits and budgets: limits.md
      - Rounding-sensitive results: rounding.md
      - Faults (generated): faults/faults.md
      - The real loop: real_loop.md
      - Benchmarks: bench.md
      - Robustness campaigns: campaigns.md
      - PUMA campaign (generated): campaign_puma/summary.md
  - Your own trajectory: trajectories.md
  - Your own loop: own_loop.md
  - Viewer: viewer.md
  - Design: design.md
  - Development: development.md
  - API reference:
      - api/index.md
      - api/simulation.md
      - api/models.md
      - api/controllers.md
      - api/trajectories.md
      - api/errors.md
      - api/campaigns.md
