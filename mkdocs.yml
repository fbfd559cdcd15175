# The documentation site: `scripts/docs.sh` builds it into site/ (`scripts/docs.sh serve`
# serves it on 127.0.0.1:8000); the suite builds it with --strict.
site_name: smofc
site_description: Sliding-mode, fault-resilient speed control of a DC servo over CAN
docs_dir: docs
site_dir: site
theme:
  name: material
  features: [navigation.sections, content.code.copy]
markdown_extensions:
  - tables
  - admonition
  - toc
  # the client guide includes docs/examples/*.py as they are, the files the suite runs
  - pymdownx.snippets:
      base_path: [docs/examples]
      check_paths: true
  - pymdownx.highlight
  - pymdownx.superfences
# the home page is README.md itself (one source): scripts/mkdocs_hooks.py
hooks: [scripts/mkdocs_hooks.py]
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
exclude_docs: |
  bench/
  examples/
nav:
  - Home: index.md
  - Guides:
      - Quick start: guide/quickstart.md
      - The drive and fault injection: guide/drive.md
      - The control core: guide/core.md
      - The compiled core: guide/compiled.md
      - The real-time daemon: guide/daemon.md
      - Several axes on one bus: guide/axes.md
      - The Python client: guide/client.md
      - The lockstep simulator: guide/simulator.md
      - Experiments and robustness: guide/experiments.md
      - Studies: guide/studies.md
      - Commissioning: guide/commissioning.md
      - Transports and the guest: guide/transports.md
      - On a rig: rig-guide.md
  - Architecture: architecture.md
  - Reference:
      - Configuration: reference/config.md
      - CLI: reference/cli.md
      - CAN protocol: reference/protocol.md
  - Performance: performance.md
  - Reproduction: reproduction.md
  - Reliability: reliability.md
  - Tests: tests.md
  - Reports:
      - The paper's experiments: paper-report/report.md
      - Robustness: robustness-report/robustness.md
