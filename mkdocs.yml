# MkDocs Material with mkdocstrings, as CleanRL: the docs most readers of this field know, and
# Markdown pages whose code blocks the tests run as they are (Sybil), as they run the README's.
site_name: Bayes-Lab
site_description: Detecting switching opponents under partial observability, and reusing the right response
docs_dir: docs
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - search.highlight
    - content.code.copy
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - The world: world.md
  - Detectors and their signals: detectors.md
  - The offline stage and the shipped library: offline.md
  - Outputs, folders and resume: outputs.md
  - Opponents: opponents.md
  - 'Search: looking ahead': search.md
  - Results: results.md
  - Performance: performance.md
  - Many cores and machines: scaling.md
  - Reproducibility: reproducibility.md
  - API reference: api.md
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            show_source: false
            show_root_heading: true
            heading_level: 2
            members_order: source
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
