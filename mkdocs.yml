# The documentation site: `make docs` (= mkdocs build --strict). Nothing here needs the network at build time:
# the tables of settings, activations, problem-file entries and the result.json format are rendered from the
# code by docs/hooks.py, the tutorial script and the JSON schema are included by pymdownx.snippets.
site_name: nnsos
site_description: Sum-of-squares stability verification of neural-network control loops, independently checked
docs_dir: docs
exclude_docs: |
  hooks.py
  __pycache__/

validation:  # broken links between pages and to headings fail the strict build
  links:
    anchors: warn
    unrecognized_links: warn

theme:
  name: material
  font: false  # no web fonts: the site reads offline
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - toc.follow

hooks:
  - docs/hooks.py

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            docstring_section_style: table
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_symbol_type_heading: true
            members_order: source
            merge_init_into_class: true
            separate_signature: true
            show_signature_annotations: true
            filters: ["!^_"]

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.details
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

extra_javascript:
  - javascripts/mathjax.js
  - https://unpkg.com/mathjax@3/es5/tex-mml-chtml.js  # loaded by the browser, not at build time

nav:
  - Home: index.md
  - Installation and quick start: install.md
  - Tutorial: tutorial.md
  - Methods:
      - Overview: methods/index.md
      - global: methods/global.md
      - local: methods/local.md
      - local-sdp-only: methods/local-sdp-only.md
      - reduced: methods/reduced.md
      - sequential (Algorithm 1): methods/sequential.md
      - iqc: methods/iqc.md
  - Problem files: problem-files.md
  - result.json: result-json.md
  - Benchmarks: benchmarks.md
  - Python API: api.md
