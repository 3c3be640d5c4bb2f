# The flatuav documentation site: `make docs` builds it with `mkdocs build --strict` into build/site.
# Versions are pinned in pyproject.toml's `test` extra. How to write a page: docs/development.md.
site_name: flatuav
site_description: Plan, fly and analyse UAV aerial-manipulation experiments (PX4 local NED).
docs_dir: docs
site_dir: build/site
strict: true
use_directory_urls: false   # the site opens from the file system too (build/site/index.html)

exclude_docs: |
  _hooks/
  notes/

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
  not_found: warn

hooks:
  - docs/_hooks/flatuav_docs.py

theme:
  name: material
  features:
    - navigation.sections
    - navigation.indexes
    - navigation.top
    - content.code.copy
    - search.suggest
  palette:
    - scheme: default
      primary: blue grey

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [build/docs-api-src]   # laid out by docs/_hooks/flatuav_docs.py
          options:
            docstring_style: numpy
            docstring_options:
              warn_missing_types: false   # the project's numpydoc writes `name:`, types in the signature
              warn_unknown_params: true   # a documented parameter the signature lacks fails the build
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            heading_level: 2
            members_order: source
            filters: ["!^_"]
            show_if_no_docstring: true
            show_signature_annotations: true
            separate_signature: true
            merge_init_into_class: true
            show_submodules: false

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Tutorials:
      - Plan and fly your first grasp: tutorials/first-grasp.md
      - Fly it on PX4 SITL, then a real vehicle: tutorials/px4-sitl.md
      - Report and replay a real flight log: tutorials/real-log.md
      - Stream the arm's servo schedule to the MCU: tutorials/arm-mcu.md
      - Run a campaign on your laptop, then on a cluster: tutorials/campaign.md
  - Concepts:
      - Frames and units: concepts/frames-and-units.md
      - How a plan is made: concepts/planning.md
      - The plan format: concepts/plan-format.md
      - How a report aligns a flight with its plan: concepts/report-alignment.md
      - The grasp outcome: concepts/grasp-outcome.md
      - Flight conditions: concepts/flight-conditions.md
      - The simulated clock and lockstep: concepts/simulated-clock.md
      - Why PX4 needed the tuning it did: concepts/px4-tuning.md
      - The paper's controllers on our plant: concepts/paper-controllers.md
  - Reference:
      - Command line: reference/cli.md
      - Exit codes and guarantees: reference/exit-codes.md
      - Resource ceilings: reference/resource-ceilings.md
      - File formats: reference/file-formats.md
      - Export and upload: reference/export-and-upload.md
      - The built-in vehicle: reference/builtin-vehicle.md
      - The PX4 SITL bridge: reference/hil-bridge.md
      - Logs, conversion and salvage: reference/logs.md
      - MAVLink and ArduPilot logs: reference/mavlink-and-ardupilot-logs.md
      - Replay in Rerun: reference/replay.md
      - Post-flight reports: reference/report.md
      - Campaigns: reference/campaign.md
      - Servo link protocol: reference/servo-protocol.md
      - Plant model: reference/plant-model.md
      - Benchmarks: reference/benchmarks.md
      - Python API:
          - reference/api/index.md
          - Core: reference/api/core.md
          - Planning: reference/api/planning.md
          - Firmware bridge: reference/api/firmware_bridge.md
          - Plant and controllers: reference/api/hil.md
          - Built-in vehicle: reference/api/hil_vehicle.md
          - PX4 SITL bridge: reference/api/hil_bridge.md
          - Logs: reference/api/logs.md
          - Analysis: reference/api/analysis.md
          - Campaigns: reference/api/campaign.md
          - Examples: reference/api/examples.md
  - Development: development.md
