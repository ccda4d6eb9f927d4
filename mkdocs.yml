site_name: trajopt_sat
site_description: Route planning for teams of fixed-wing UAVs on search-and-track missions
docs_dir: docs
exclude_docs: |
  _hooks/
site_dir: site
strict: true
validation:
  anchors: warn          # a link to a missing heading fails --strict too

theme:
  name: material
  font: false          # no web fonts: the site builds and reads without a network
  features:
    - navigation.tabs
    - navigation.sections
    - navigation.top
    - navigation.indexes
    - search.highlight
    - content.code.copy
  palette:
    scheme: default

markdown_extensions:
  - admonition
  - attr_list
  - def_list
  - footnotes
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.superfences
  - pymdownx.highlight:
      use_pygments: true
  - pymdownx.inlinehilite

hooks:
  - docs/_hooks/docs_hooks.py   # docs/reference/cli.md: generated from trajopt_sat.cli.build_parser() at build time

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            extensions:
              - docs/_hooks/griffe_roles.py:SphinxRoles   # :func:`x` and friends shown as code
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            heading_level: 2
            members_order: source
            show_signature_annotations: false
            separate_signature: true
            merge_init_into_class: true
            filters: ["!^_"]

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Tutorials:
      - Refine your own path: tutorials/refine-your-path.md
      - Your own area: tutorials/own-area.md
      - Plans by hand: tutorials/plans-by-hand.md
      - Missions: tutorials/missions.md
      - Compare your planner: tutorials/compare-your-planner.md
      - Large evaluations: tutorials/large-evaluations.md
  - Concepts:
      - The model: concepts/model.md
      - "The objective: G and G_s": concepts/objective.md
      - The Poisson horizon: concepts/horizon.md
      - The NLP and its surrogates: concepts/surrogates.md
      - The polish: concepts/polish.md
      - Anytime planning: concepts/anytime.md
      - Real-time missions: concepts/realtime-missions.md
  - Reference:
      - Command line: reference/cli.md
      - Python API: reference/api.md
      - Plan files: reference/plan-files.md
      - Map files: reference/map-files.md
      - Scenario files: reference/scenario-files.md
      - Mission files: reference/mission-files.md
      - The planner contract: reference/planner-contract.md
      - Peer baselines: reference/peers.md
      - Exports: reference/exports.md
      - Flight check: reference/flight-check.md
      - The html map: reference/html-map.md
      - Units: reference/units.md
      - Bad input: reference/errors.md
  - Results:
      - results/index.md
      - The main job: results/main-job.md
      - Section 3.5 examples: results/ch3-examples.md
      - Table 3.4: results/table-3-4.md
      - Poisson horizon: results/poisson-horizon.md
      - Lost hiker: results/lost-hiker.md
      - Refiner on fresh targets: results/refine-fresh.md
      - Solver comparison: results/solver-comparison.md
      - Receding-horizon missions: results/missions.md
      - Anytime planning: results/anytime.md
      - Real-time missions: results/realtime.md
      - Performance: results/performance.md
  - Architecture: architecture.md
