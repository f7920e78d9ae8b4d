# The documentation site: `./dev docs` builds it into site/ (mkdocs build --strict);
# tests/docs/test_site.py builds it in CI. Every page under docs/ must be in `nav`
# (tests/docs/test_site.py checks it), and every command shown is run by
# tests/docs/test_commands.py.
site_name: fepilot
site_description: >-
  Human-in-the-loop interaction regulation by free-energy minimization: a lane-following
  rover, a remote operator's gestures and the integrated policy.
docs_dir: docs
site_dir: site
# With --strict (./dev docs, tests/docs/test_site.py) every one of these fails the build: a page left out of the nav, a link to a
# missing page or anchor, a link that leaves docs/.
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

theme:
  name: material
  features:
    - navigation.sections
    - navigation.indexes
    - navigation.top
    - content.code.copy
    - search.highlight
  palette:
    - media: "(prefers-color-scheme: light)"
      scheme: default
      toggle:
        icon: material/brightness-7
        name: Dark mode
    - media: "(prefers-color-scheme: dark)"
      scheme: slate
      toggle:
        icon: material/brightness-4
        name: Light mode

markdown_extensions:
  - admonition
  - tables
  - attr_list
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.arithmatex:
      generic: true

# MathJax renders the $$ ... $$ blocks in the reader's browser; nothing is fetched at build time.
extra_javascript:
  - javascripts/mathjax.js
  - https://cdn.jsdelivr.net/npm/mathjax@3/es5/tex-mml-chtml.js

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            show_source: false
            members_order: source
            heading_level: 2
            show_root_heading: true
            show_root_full_path: true
            show_signature_annotations: true
            separate_signature: true
            filters: ["!^_"]

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Tutorials:
      - tutorials/index.md
      - "Straight lane (Fig. 3)": tutorials/straight-lane.md
      - "Full lap (Fig. 4)": tutorials/full-lap.md
      - "Learning the robot (Fig. 1)": tutorials/adaptive-loop.md
  - Guides:
      - The integrated policy: policy.md
      - Langevin sampling: langevin.md
      - Learning the environment model: learning.md
      - Pooling several people: pooling.md
      - Trust learned by free energy: trust.md
      - Look-ahead (horizon): horizon.md
      - Hard safety constraints: safety.md
      - Several robots: fleet.md
      - The simulated testbed: simulator.md
      - Perception: perception.md
      - The operator side: operator.md
      - The live system: live.md
      - The console: console.md
      - The paper's experiments: experiments.md
      - Parameter studies on Dask: sweep.md
      - Deployment on a Duckiebot: deployment.md
  - API reference:
      - api/index.md
      - core: api/core.md
      - rover: api/rover.md
      - sim: api/sim.md
      - perception: api/perception.md
      - human: api/human.md
      - link: api/link.md
      - drive: api/drive.md
      - live: api/live.md
      - console: api/console.md
      - experiments: api/experiments.md
      - recording: api/recording.md
      - ros: api/ros.md
      - cli: api/cli.md
  - Development:
      - Interfaces between the blocks: dev/CONTRACTS.md
