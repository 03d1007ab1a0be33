site_name: ngcryo
site_description: >-
  Freezing-induced damage in tissue on NGSolve/Netgen: the coupled model of Saeedi,
  Devireddy & Kothari, J. Mech. Phys. Solids (2026), arXiv:2511.15500
docs_dir: docs
# the Griffe extension of the API reference is Python, not a page
exclude_docs: |
  griffe/
theme:
  name: mkdocs
nav:
  - Home: index.md
  - Cases: cases.md
  - Scene files: scene-files.md
  - Validation: validation.md
  - Accuracy: accuracy.md
  - Studies: studies.md
  - Modelling choices: modelling-choices.md
  - Stability: stability.md
  - Parallel runs (MPI): parallel.md
  - API reference: api.md
markdown_extensions:
  - toc:
      permalink: true
  - tables
  - fenced_code
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            extensions:
              - docs/griffe/namespace_subpackages.py:NamespaceSubpackages
            docstring_style: google
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            filters: ["!^_"]
