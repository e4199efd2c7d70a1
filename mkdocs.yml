site_name: fastslam-bench
site_description: A benchmark and comparison harness for 2D LiDAR SLAM (grid FastSLAM, PSO / DE moves, baselines)
docs_dir: docs
site_dir: site          # ignored by git; CI builds into a temporary folder with --site-dir
strict: true
exclude_docs: |
  hooks/

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.suggest

hooks:
  - docs/hooks/site.py   # the CLI reference from the argparse parser; the committed reports as pages

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            show_source: false
            show_root_heading: true
            heading_level: 2
            members_order: source
            docstring_style: sphinx
            show_if_no_docstring: false
            filters: ["!^_"]

markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - attr_list
  - pymdownx.details
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true    # a snippet of a file that is gone fails the build
  - pymdownx.arithmatex:
      generic: true

validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    unrecognized_links: warn

# Pages land in one of these sections. New pages go in their section, one line each:
#   User guide, after Estimators: graph-slam.md (the gtsam pose-graph estimator)
#   Studies, after Real-data notes: robustness.md (fuzzing and signals), corridors.md (the corridors study)
# A new committed report folder (reports/NAME/) is one line under "Committed reports" and one name
# in REPORTS in docs/hooks/site.py (reports/smoke, rendered by CI, is deliberately not a page).
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - User guide:
      - Datasets: datasets.md
      - Estimators: estimators.md
      - Graph SLAM (gtsam): graph-slam.md
      - Reports and statistics: reports.md
      - Reproducibility: reproducibility.md
  - Studies:
      - Real-data notes: real-data.md
      - Robustness (fuzzing, signals): robustness.md
      - Blind corridors: corridors.md
  - Extending: extending.md
  - Committed reports:
      - Paper suite: reports/paper/README.md
      - Real logs: reports/real/README.md
      - Noise suite: reports/noise/README.md
      - Corridors suite: reports/corridors/README.md
  - Reference:
      - Command line: cli.md
      - Python API: api.md
  - Project:
      - Changelog: changelog.md
      - Contributing: contributing.md
      - Citing: citing.md
