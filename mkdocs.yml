# The documentation site: `pip install -e ".[docs]"`, then `mkdocs serve` (live preview) or
# `mkdocs build --strict` (what .ci/run does; offline: no plugin fetches anything).
site_name: voldist_jax
site_description: Measure and minimize the volumetric distortion of maps between tetrahedral meshes, in JAX.
repo_name: voldist_jax
docs_dir: docs
strict: true
exclude_docs: |
  hooks/
  benchmarks/results/

theme:
  name: material
  font: false  # no Google Fonts download: the build and the site work offline
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - toc.follow
  palette:
    - scheme: default
      toggle: {icon: material/brightness-7, name: dark mode}
    - scheme: slate
      toggle: {icon: material/brightness-4, name: light mode}

validation:
  nav:
    omitted_files: warn
    not_found: warn
    absolute_links: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn

hooks:
  - docs/hooks/cli_reference.py
  - docs/hooks/api_reference.py
  - docs/hooks/sphinx_roles.py

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            extensions:
              - docs/hooks/griffe_doctests.py:FenceDoctests
            docstring_style: google
            docstring_section_style: list
            show_root_heading: false
            show_root_toc_entry: false
            show_source: false
            show_if_no_docstring: true
            show_signature_annotations: true
            separate_signature: true
            signature_crossrefs: true
            members_order: source
            filters: ["!^_"]
            heading_level: 2
            show_symbol_type_heading: true
            show_symbol_type_toc: true
            merge_init_into_class: true

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.snippets:
      base_path: [.]
      check_paths: true  # a missing included file (a benchmark's results, CHANGELOG.md) fails the build
  - pymdownx.arithmatex:
      generic: true

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - CLI reference: cli.md
  - In your own JAX code: guide.md
  - API reference:
      - api/index.md
      - Core (measures, energies): api/core.md
      - Geometry (files, domains, maps): api/geometry.md
      - Optimization: api/optim.md
      - Projected Newton: api/newton.md
      - Untangling: api/untangle.md
      - Parametrization: api/parametrize.md
      - Application: api/app.md
      - Errors: api/errors.md
  - Equations → functions: equations.md
  - Design: design.md
  - Dependencies and their traps: dependencies.md
  - Experiments: experiments.md
  - Benchmarks: benchmarks.md
  - Changelog: changelog.md
