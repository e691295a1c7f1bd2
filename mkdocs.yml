site_name: vfkit
site_description: Virtual-fixture assistance (vector-field inequalities, one QP per step) for robot-aided surgery
docs_dir: docs
# the API reference's griffe extension (docs/_ext) is not a page
exclude_docs: |
  _ext/
site_dir: site
strict: true
# a link to a missing page or anchor fails the strict build (mkdocs 1.6 only reports anchors
# at INFO otherwise)
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Home: index.md
  - The VFI method: vfi.md
  - The controller: controller.md
  - Adding a constraint type: extending.md
  - Anatomy as a constraint: anatomy.md
  - TOML files: toml.md
  - Robots and calibration: robots.md
  - Exporting to ROS 2 (MCAP): export.md
  - Live on ROS 2: ros2.md
  - Simulated operators: operators.md
  - A user study with people: user-study.md
  - Security: security.md
  - Parameter sweeps: sweep.md
  - The paper's setup: paper.md
  - Measured results:
      - Benchmarks: results/benchmarks.md
      - "Sweep: r_guide x gamma": results/sweep_rguide_gamma.md
  - API reference:
      - api/index.md
      - vfkit.controller: api/controller.md
      - vfkit.constraints: api/constraints.md
      - vfkit.objectives: api/objectives.md
      - vfkit.presets: api/presets.md
      - vfkit.workspace: api/workspace.md
      - vfkit.robots: api/robots.md
      - vfkit.chain: api/chain.md
      - vfkit.distances: api/distances.md
      - vfkit.fixedla: api/fixedla.md
      - vfkit.teleop: api/teleop.md
      - vfkit.sim: api/sim.md
      - vfkit.safety: api/safety.md
      - vfkit.interop: api/interop.md
      - vfkit.ros2: api/ros2.md
      - vfkit.sweep: api/sweep.md
      - vfkit.userstudy: api/userstudy.md
      - vfkit.errors: api/errors.md
      - vfkit.procs: api/procs.md
      - vfkit.web: api/web.md
      - vfkit.numba_cache: api/numba_cache.md
plugins:
  - search
  # the API reference (docs/api/) from the docstrings: griffe reads src/ statically
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            # the docstrings are free-form prose and formulas (no Args:/Returns: sections)
            docstring_style: null
            # the pair types' constructors, made from their keyword tables (docs/_ext)
            extensions:
              - docs/_ext/pair_signatures.py:PairSignatures
            filters: public
            members_order: source
            merge_init_into_class: true
            show_root_heading: true
            show_root_full_path: true
            show_source: false
            show_bases: true
            show_signature_annotations: true
            separate_signature: true
            signature_crossrefs: true
            show_symbol_type_heading: true
            show_symbol_type_toc: true
            show_if_no_docstring: true
            heading_level: 2
