# The documentation site: `make docs` (mkdocs build --strict) writes it to site/.
# Broken links, broken cross-references and missing pages fail the build; the style of a
# docstring does not (see the mkdocstrings options below).
site_name: prrs
site_description: Motion control for a 6-PRRS parallel robot
docs_dir: docs
site_dir: site
strict: true
# The griffe extension below is build code, not a page.
exclude_docs: |
  griffe_rst.py

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - toc.follow

nav:
  - Home: index.md
  - The robot model: model.md
  - Planner: planner.md
  - Protocol: protocol.md
  - Servo mode: servo.md
  - Clocks and drives: clocks.md
  - Execution tests: testing.md
  - Real drives (CANopen): drives.md
  - Simulation: simulation.md
  - Diagnostics: diagnostics.md
  - Reliability: reliability.md
  - Deployment: deploy.md
  - Command line: cli.md
  - API reference:
      - api/index.md
      - control: api/control.md
      - control.kinematics: api/kinematics.md
      - control.dynamics: api/dynamics.md
      - control.workspace: api/workspace.md
      - control.pose: api/pose.md
      - control.errors: api/errors.md
      - planner.plan: api/plan.md
      - planner.request: api/request.md
      - planner.trajectory: api/trajectory.md
      - planner.frames: api/frames.md
      - service.client: api/client.md
      - service.testing: api/testing.md
      - service.protocol: api/protocol.md
      - service.recording: api/recording.md
      - service.node.clock: api/clock.md
      - service.stack.launch: api/launch.md
      - control.sim.plant: api/plant.md

validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.superfences
  - pymdownx.arithmatex:
      generic: true

# Math: arithmatex keeps the TeX intact and MathJax typesets it in the browser. Without
# the script (offline) the formulas show as their TeX source.
extra_javascript:
  - javascripts/mathjax.js
  - https://cdn.jsdelivr.net/npm/mathjax@3/es5/tex-mml-chtml.js

plugins:
  - search
  - autorefs
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          # Static analysis of the source tree (nothing is imported).
          paths: [.]
          options:
            # Docstrings here are numpy-style where they have sections, with
            # reStructuredText roles and `.. math::` in the text; docs/griffe_rst.py turns
            # the roles into cross-references (or plain code where the target is not in
            # the reference) and the math into arithmatex blocks.
            docstring_style: numpy
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false
              warnings: false
            extensions:
              - docs/griffe_rst.py:RstMarkup
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_if_no_docstring: false
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            filters: ["!^_"]
            heading_level: 2
            merge_init_into_class: true
            docstring_section_style: list
