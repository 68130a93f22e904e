site_name: swingleg
site_description: Dynamics and disturbance rejection of limit cycle walkers (Hobbelen & Wisse 2008, made rerunnable)
docs_dir: docs
site_dir: site
strict: true

# every kind of broken link is a warning, so that `mkdocs build --strict` fails on it
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

theme:
  name: material
  features:
    - navigation.sections
    - navigation.indexes
    - navigation.top
    - content.code.copy
    - search.highlight

markdown_extensions:
  - tables
  - toc:
      permalink: true
  - admonition
  - pymdownx.superfences
  - pymdownx.highlight

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            heading_level: 2
            merge_init_into_class: true

nav:
  - Home: index.md
  - Getting started: getting_started.md
  - Conventions and units: conventions.md
  - Walkers:
      - walkers/index.md
      - The simple walker and Garcia's model: walkers/simple.md
      - The realistic walker: walkers/realistic.md
      - "The realistic walker's Floquet modes": realistic_modes.md
      - The realistic controller study: controller_study.md
  - The analyses: analyses.md
  - Command reference: commands.md
  - Bad input and failures: bad_input.md
  - Meta's hardware and its FMU: hardware.md
  - The co-simulation: cosimulation.md
  - FMI tools, the FMUs and the SSP system: fmi.md
  - Reproduction:
      - reproduction/index.md
      - Report: reproduction/report.md
  - Beyond the paper:
      - beyond.md
      - A calibrated GSN: calibrated_gsn.md
      - "The basin's edge: saddle gaits and the fold": basin_boundary.md
  - Benchmarks: benchmarks.md
  - Architecture: architecture.md
  - API:
      - symbolic: api/symbolic.md
      - linsys: api/linsys.md
      - hardware: api/hardware.md
      - fmu: api/fmu.md
      - swingleg: api/swingleg.md
