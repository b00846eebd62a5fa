# The documentation site: .venv/bin/mkdocs build --strict (CI) or .venv/bin/mkdocs serve.
site_name: o2o-select
site_description: Adaptive policy selection and fine-tuning under interaction budgets for offline-to-online RL
docs_dir: docs
site_dir: site
strict: true

# MkDocs' own readthedocs theme: no theme package to keep in step with MkDocs.
theme:
  name: readthedocs
  highlightjs: false   # pymdownx.highlight colours code at build time (Pygments)
  navigation_depth: 3

extra_css:
  - css/pygments.css

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Installation: install.md
  - Your own system: own-system.md
  - How it works: method.md
  - Strategies: strategies.md
  - Commands: cli.md
  - A run folder: run-folder.md
  - The experiment pipeline: pipeline.md
  - The curve-bank format: curve-bank.md
  - Decisions the paper leaves open: open-decisions.md
  - Architecture: architecture.md
  - Reference:
      - reference/index.md
      - The Python API: reference/api.md
      - Budget and arenas: reference/budget.md
      - Strategies: reference/strategies.md
      - Testing strategies: reference/testing.md
      - Forecasts: reference/forecast.md
      - Curve banks: reference/bank.md
      - Journal: reference/journal.md
      - Kept pools and attached OPE: reference/keep.md
      - Errors and warnings: reference/errors.md

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences

validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    unrecognized_links: warn

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            # Sphinx roles (:class:`X`) in the docstrings, shown as code.
            extensions:
              - scripts/docs_roles.py:SphinxRolesAsCode
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            heading_level: 2
            members_order: source
            merge_init_into_class: true
            filters: ["!^_"]
            show_signature_annotations: true
            separate_signature: true
