site_name: EvoRobogami
site_description: Human-in-the-loop evolutionary robotics after the GECCO 2022 paper "EvoRobogami"
docs_dir: docs
site_dir: site
# Offline build and offline reading: no web fonts, no plugin that fetches anything; the search index is built
# locally and, with the offline plugin, embedded so that search works from site/index.html opened as a file.
theme:
  name: material
  font: false
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
  palette:
    - scheme: default
      toggle: {icon: material/brightness-7, name: Dark mode}
    - scheme: slate
      toggle: {icon: material/brightness-4, name: Light mode}
extra:
  # The offline plugin's web-worker shim for file://, a local copy (it would otherwise be loaded from unpkg.com).
  polyfills:
    - assets/vendor/iframe-worker/shim.js
plugins:
  - search
  - offline
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [build/api-source]  # the package as it installs, laid out by docs/hooks/reference.py
          options:
            docstring_style: sphinx
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            show_signature_annotations: true
            separate_signature: true
            heading_level: 3
            members_order: source
hooks:
  - docs/hooks/reference.py
exclude_docs: |
  hooks/
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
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
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - "Tutorial: from a study to a report": tutorial.md
  - Running a study:
      - Set up and run: study/running.md
      - What a participant sees: study/participant.md
      - Study config: study/config.md
      - An online study: study/online.md
      - Scripted replay and synthetic participants: study/replay.md
  - Evolution and campaigns: evolution.md
  - Analysis:
      - Reports: analysis.md
      - Replication of the paper: replication.md
  - Benchmarks and capacity: benchmarks.md
  - Architecture:
      - Rooms and data flow: architecture.md
      - Designs and simulation: simulation.md
      - Rendering: rendering.md
  - Reference:
      - CLI: reference/cli.md
      - File formats: reference/formats.md
      - Python API: reference/api.md
  - FAQ and troubleshooting: faq.md
  - Changelog: changelog.md
