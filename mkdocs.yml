site_name: EvoRobogami
site_description: Human-in-the-loop evolutionary robotics after the GECCO 2022 paper "EvoRobogami"
docs_dir: docs
site_dir: site
# Offline build: no web fonts, no plugin that fetches anything; the search index is built locally.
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
plugins:
  - search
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
  - Changelog: changelog.md
