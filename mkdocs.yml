site_name: plumebench
site_description: Gas dispersion scenarios, filament plume datasets and gas source localization trials without ROS
repo_name: plumebench
docs_dir: docs
site_dir: site
strict: true
theme:
  name: readthedocs
  navigation_depth: 3
exclude_docs: |
  *.py
  *.jsonl
  study/*/summary.md
# The sweep pages are reached from the study report's links, not from the nav.
not_in_nav: |
  study/sweeps/
markdown_extensions:
  - toc:
      permalink: true
  - tables
  - fenced_code
  - admonition
hooks:
  - docs/_hooks.py
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [build/docs-api-src]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            heading_level: 2
            members_order: source
            show_signature_annotations: true
            separate_signature: true
            filters: ["!^_"]
validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    unrecognized_links: warn
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - User guide:
      - Scenario files: guide/scenarios.md
      - Environments (geometry): guide/environment.md
      - "Stage 1: wind": guide/wind.md
      - CFD wind: guide/cfd-wind.md
      - "Stage 2: dispersion": guide/dispersion.md
      - "Stage 3: player": guide/player.md
      - "Stage 3: sensors": guide/sensors.md
      - "Stage 3: robot and trials": guide/trials.md
      - Algorithms: guide/algorithms.md
      - More algorithms: guide/algorithms-extended.md
      - Robustness: guide/robustness.md
      - Python API guide: guide/python-api.md
  - The study:
      - Experiments and the study: guide/experiments.md
      - Study results: guide/study.md
      - Study report: study/report.md
  - Datasets and bridges:
      - "Datasets: check, share, cite": guide/datasets.md
      - From GADEN and OpenFOAM: guide/importing.md
      - Bridges (ParaView, ROS 2, GADEN, Foxglove): guide/bridges.md
  - Reference:
      - File formats: formats.md
      - Design and contracts: design.md
      - Python API:
          - Overview: api/index.md
          - Scenario and utilities: api/scenario.md
          - Formats and interop: api/formats.md
          - "Stage 1: wind": api/stage1.md
          - "Stage 2: dispersion": api/stage2.md
          - "Stage 3: player and trials": api/stage3.md
          - Algorithms: api/algorithms.md
          - Study and datasets: api/study.md
  - Performance:
      - Benchmarks: benchmarks.md
      - Performance notes: guide/performance.md
  - Contributing: contributing.md
  - Changelog: changelog.md
