site_name: vfkit
site_description: Virtual-fixture assistance (vector-field inequalities, one QP per step) for robot-aided surgery
docs_dir: docs
site_dir: site
strict: true
nav:
  - Home: index.md
  - The VFI method: vfi.md
  - The controller: controller.md
  - Adding a constraint type: extending.md
  - The paper's setup: paper.md
  - Measured results: results/benchmarks.md
