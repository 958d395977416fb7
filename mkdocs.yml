site_name: ehss
site_description: Simulation, control and tuning of electro-hydraulic servo systems
docs_dir: docs
site_dir: build/site
theme:
  name: readthedocs
strict: true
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
  - Interpretations of the paper: interpretations.md
  - Numerics: numerics.md
  - Optimizer: optimizer.md
  - Tuning: tuning.md
  - Uncertainty: uncertainty.md
  - Analysis: analysis.md
  - Adaptive robust control: arc.md
  - Export (C, FMU): export.md
  - Equation numbers: equations.md
  - Plant models: plants.md
  - Live tuning page: app.md
  - Pareto fronts: pareto.md
  - API reference:
      - Simulation: reference/simulate.md
      - Plant: reference/plant.md
      - Controllers: reference/controllers.md
      - Objective and references: reference/objective.md
      - Optimizer: reference/optimize.md
      - Tuning: reference/tuning.md
      - Uncertainty: reference/uncertainty.md
      - Analysis: reference/analysis.md
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            docstring_options:
              warnings: false
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            heading_level: 2
            show_if_no_docstring: false
            show_signature_annotations: false
