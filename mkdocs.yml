site_name: frictionjax
site_description: >-
  Differentiable simulation and identification of mechanical linkages with
  friction, in JAX.
repo_name: frictionjax
docs_dir: docs
site_dir: build/site      # build/ is ignored by git
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - toc.follow
  palette:
    - scheme: default
      toggle:
        icon: material/weather-night
        name: Dark mode
    - scheme: slate
      toggle:
        icon: material/weather-sunny
        name: Light mode

# The hook adds the notebooks of notebooks/ to the site (rendered from their
# stored outputs by mkdocs-jupyter, never executed) and marks the figures of
# docs/report.md that are not stored in docs/.
hooks:
  - docs/_hooks.py
exclude_docs: |
  _hooks.py

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.superfences

plugins:
  - search
  - autorefs
  - mkdocs-jupyter:
      include: ["notebooks/*.ipynb"]
      execute: false
      include_source: true
      cache: false
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            docstring_section_style: list
            docstring_options:
              warn_missing_types: false
              warn_unknown_params: false
            show_root_heading: true
            show_root_full_path: true
            show_root_toc_entry: true
            show_symbol_type_heading: true
            show_symbol_type_toc: true
            show_source: false
            show_bases: true
            show_signature_annotations: true
            separate_signature: true
            signature_crossrefs: true
            members_order: source
            inherited_members: false
            filters: ["!^_"]
            heading_level: 2
            merge_init_into_class: true

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Guide:
      - Friction models: friction.md
      - Systems and parameters: systems.md
      - Your own mechanism: own-mechanism.md
      - Metrics: metrics.md
      - Identification: identification.md
      - Learned friction: learned-friction.md
      - Design with gradients: design.md
      - Solvers and gradients: solvers.md
      - Corrections to the chapter: corrections.md
  - Command line:
      - Overview: commands/index.md
      - frictionjax simulate: commands/simulate.md
      - frictionjax sweep: commands/sweep.md
      - frictionjax reproduce: commands/reproduce.md
      - frictionjax synth: commands/synth.md
      - frictionjax fit: commands/fit.md
      - frictionjax compare: commands/compare.md
      - frictionjax score: commands/score.md
      - frictionjax design: commands/design.md
  - Files:
      - Experiments (TOML): experiments.md
      - File formats: file-formats.md
  - Notebooks:
      - Reproducing the chapter: notebooks/01_reproduce_chapter.ipynb
      - Identifying friction: notebooks/02_identify_friction.ipynb
      - Batched sweeps: notebooks/03_batched_sweeps.ipynb
      - EMPS real data: notebooks/04_emps_real_data.ipynb
      - Learned friction: notebooks/05_learned_friction.ipynb
      - Design with gradients: notebooks/06_design.ipynb
      - Your own mechanism: notebooks/07_own_mechanism.ipynb
  - A reproduced run: report.md
  - API reference:
      - Friction models: api/friction.md
      - Systems and forcing: api/systems.md
      - Simulation and solvers: api/simulate.md
      - Sweeps and metrics: api/sweep.md
      - Closed-loop drives: api/controllers.md
      - Identification: api/identification.md
      - Design: api/design.md
      - EMPS carriage: api/emps.md
