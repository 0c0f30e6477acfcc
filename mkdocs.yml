# The documentation site: `mkdocs build --strict` (CI's "docs" stage) or `mkdocs serve`.
# Tools pinned in docs/requirements.txt (pip install -r docs/requirements.txt).
site_name: IBUVS testbed
site_description: A physics testbed for image-based uncalibrated visual servoing of a Kinova MICO
docs_dir: docs
site_dir: target/site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - navigation.indexes
    - content.code.copy
    - search.highlight
markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.details
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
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
not_in_nav: |
  /gym/throughput.md
  /gym/pixel_paths.md
  /experiments/figures/provenance.md
  /benchmark/variants/leaderboard.md
  /benchmark/leaderboard.md
  /rl/results.md
  /results/generated/*.md
  /table5/tables.md
  /speed/README.md
  /gym/*.md
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Concepts:
      - The crates as the paper's block diagram: concepts/architecture.md
      - The loop and its stages: concepts/loop.md
      - Calibration-free by construction: concepts/calibration-free.md
      - Choices the paper leaves open: concepts/paper-choices.md
  - Guides:
      - Write a scenario: guides/scenarios.md
      - Add a controller (Rust or Python): guides/controllers.md
      - Python: guides/python.md
      - Tune gains: guides/tuning.md
      - Benchmark: guides/benchmark.md
      - Gymnasium and learning: guides/gym.md
      - The viewer and remote viewing: guides/viewer.md
      - Faults and the watchdog: guides/faults.md
      - The rendered camera: guides/rendered-camera.md
  - Experiments:
      - experiments/index.md
      - "Experiment 1: eye-in-hand": experiments/eye-in-hand.md
      - "Experiment 2: eye-to-hand": experiments/eye-to-hand.md
      - "Experiment 3: Table 5": experiments/table5.md
  - Results:
      - results/index.md
      - Table 5 under three protocols: results/table5.md
      - Table 5 searched: results/table5-search.md
      - Table 5 search report (generated): table5/README.md
      - Benchmark leaderboard: results/leaderboard.md
      - Speed: results/speed.md
      - Explicit and implicit IBUVS-F (generated): discretization/README.md
      - The discretization against the rate (generated): discretization/rates/README.md
      - The four-feature law over 10 minutes: results/four-feature-law.md
      - The arm as built: results/as-built.md
      - The rendered camera: results/rendered.md
      - Gymnasium throughput: results/gym.md
      - Learning (PPO residual): results/rl.md
      - Tuning: results/tune.md
      - A newcomer's path (generated): results/newcomer.md
  - Reference:
      - Command line (generated): reference/cli.md
      - Scenario format (generated): reference/scenario.md
      - Python API (generated): reference/python.md
      - Trace columns and the summary: reference/trace.md
      - Rust API: reference/rust.md
