# The documentation site: `mkdocs build --strict` (tests/test_docs.py runs it) or
# `mkdocs serve` for a live preview. Needs the docs extra: pip install -e '.[docs]'.
# The built site goes to site/ (not committed).
site_name: qh-sandbox
site_description: >-
  An interactive browser sandbox and a headless command line for the quasi-harmonic velocity
  potential fields of Nie & Necsulescu, "Quasi-harmonic Functions Approach to
  Human-following Robots".
copyright: Copyright &copy; 2026 the qh-sandbox developers (MIT licence)
docs_dir: docs
site_dir: site
strict: true
hooks:
  - docs/hooks.py      # doctests in docstrings render as code
exclude_docs: |
  hooks.py

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: numpy
            show_root_heading: false
            show_source: false
            members_order: source
            show_signature_annotations: true
            separate_signature: true
            heading_level: 2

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

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - The sandbox and its lessons: sandbox.md
  - Teaching with it in class: teaching.md
  - Scenes: scenes.md
  - "Gallery: the paper's figures": gallery.md
  - Command line: cli.md
  - Limits: limits.md
  - Parameter studies: studies.md
  - Scaling out on a cluster: cluster.md
  - API reference:
      - api/index.md
      - "qhcore: the main API": api/qhcore.md
      - qhcore.scene: api/scene.md
      - qhcore.keys: api/keys.md
      - qhcore.field: api/field.md
      - qhcore.critical: api/critical.md
      - qhcore.continuation: api/continuation.md
      - qhcore.streamlines: api/streamlines.md
      - qhcore.sensed: api/sensed.md
      - qhcore.sensed_critical: api/sensed_critical.md
      - qhcore.robots: api/robots.md
      - qhcore.human: api/human.md
      - qhcore.world: api/world.md
      - qhcore.sim: api/sim.md
      - qhcore.outcomes: api/outcomes.md
      - qhcore.study: api/study.md
      - qhcore.types: api/types.md
  - Design notes: design.md
  - Development: development.md
  - Changelog: changelog.md
