site_name: avctl
site_description: Coordinated PSO-PID speed control and LPV-MPC steering of automated cars, in simulation
repo_name: avctl
docs_dir: docs
strict: true
theme:
  name: material
  font: false          # no web fonts: the site works offline, as avctl does
  features:
    - navigation.sections
    - content.code.copy
nav:
  - Quick start: index.md
  - Concepts: concepts.md
  - The paper, reproduced: paper.md
  - Plants: plants.md
  - Scenarios: scenarios.md
  - Reactive traffic: traffic.md
  - The CommonRoad competition: competition.md
  - Controllers: controllers.md
  - Robustness: robustness.md
  - Campaigns: campaigns.md
  - Tuning a controller: tuning.md
  - Command line: cli.md
  - Results, trace and metrics: results.md
  - Benchmarks: benchmarks.md
  - Development: development.md
  - API reference: api.md
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            members_order: source
            show_signature_annotations: true
            separate_signature: true
exclude_docs: |
  *.py
