site_name: tendonlab
site_description: A Python toolkit for cable-driven continuum robots
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
hooks:
  - docs/hooks/api_reference.py
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            show_source: false
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            filters: ["!^_"]
            show_if_no_docstring: true
            heading_level: 2
exclude_docs: |
  hooks/
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - User guide:
      - Models: guide/models.md
      - Robots and the bench: guide/robots.md
      - Data: guide/data.md
      - Supervised control: guide/supervised.md
      - Reinforcement learning: guide/rl.md
      - Trajectories and following: guide/follow.md
      - Experiments: guide/experiments.md
      - Tuning on several machines: tuning.md
      - The live console: console.md
  - Reference:
      - Kinematics: kinematics.md
      - Models compared (Cosserat rod): models.md
      - Simulated structures: structures.md
      - Bench protocol: bench-protocol.md
      - Bench over Modbus: bench-modbus.md
      - Architecture: architecture.md
      - Testing: testing.md
      - API reference: reference/index.md
  - Results:
      - Overview: results.md
      - Figures: figures.md
      - Supervised: results-supervised.md
      - Multi-segment: multi-segment.md
      - Reinforcement learning: results-rl.md
      - Real data: results-realdata.md
      - Bench: results-bench.md
      - Reliability: reliability.md
