# The documentation site: `pip install -e '.[docs]' && mkdocs build --strict` (CI runs it).
# API pages are generated from the docstrings (numpydoc) by docs/_hooks/api_pages.py, one
# page per public module found under formopt/, so a module added or moved needs no edit here.
site_name: formopt
site_description: Certified obstacle avoidance in formation (Ögren & Leonard, ICRA 2003)
docs_dir: docs
site_dir: site
strict: true
exclude_docs: |
  _hooks/
hooks:
  - docs/_hooks/api_pages.py

theme:
  name: material
  features:
    - navigation.sections
    - navigation.indexes
    - content.code.copy
    - search.highlight
  palette:
    - scheme: default
      primary: indigo

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.inlinehilite

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            extensions:
              - docs/_hooks/sphinx_roles.py:SphinxRoles
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            filters: ["!^_"]
            show_submodules: false
            merge_init_into_class: true

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

nav:
  - Home: index.md
  - User guide:
      - Reproducing the paper: guide/paper.md
      - Running scenarios: guide/run.md
      - Formation files: guide/formations.md
      - Scenario files: guide/scenarios.md
      - Maps: guide/maps.md
      - Figures: guide/figures.md
      - Campaigns (sweep): guide/sweep.md
  - Command line: cli.md
  - Theory:
      - Formation control: theory/formation-control.md
      - Certification: theory/certification.md
      - The FLO: theory/flo.md
      - Navigation function: theory/navfn.md
      - CDWA planner: theory/cdwa.md
      - Sensing: theory/sensing.md
  - Design:
      - Design: design.md
      - Architecture: architecture.md
      - API contract: api-contract.md
      - Conventions: conventions.md
      - Limits and hostile inputs: limits.md
  # Replaced by the hook with one page per public module of formopt (api/index.md first).
  - API reference: api/index.md
  - Changelog: changelog.md
