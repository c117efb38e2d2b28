# The docs site: `mkdocs build --strict` (.ci/run does), `mkdocs serve` to read it while writing.
# The CLI and HTTP references and the Measured page are generated at build time
# (fidelity/docs_hooks.py): nothing in them is typed by hand.
site_name: fidelity
site_description: Per-GPU quality settings for mobile games
docs_dir: docs
site_dir: out/site
strict: true
exclude_docs: |
  examples/*.py
theme:
  name: material
  font: false  # no Google fonts: the site reads offline
  features:
    - navigation.sections
    - content.code.copy
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Your game: your-game.md
  - Serving: serving.md
  - Client protocol: client-protocol.md
  - The model: model.md
  - Measured: measured.md
  - Reference:
      - CLI: reference/cli.md
      - HTTP API: reference/api.md
hooks:
  - fidelity/docs_hooks.py
markdown_extensions:
  - admonition
  - tables
  - attr_list
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.details
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
validation:
  links:
    not_found: warn
    anchors: warn
