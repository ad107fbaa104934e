# The documentation site: `pip install -e ".[docs]" && mkdocs build --strict`, offline:
# the built-in theme and search, no other plugins, the hooks local files in docs_hooks/.
# tests/test_docs_site.py builds it and checks that every page under docs/ is in the nav.
site_name: nicag
site_description: Continual learning of anthropomorphic grasping
docs_dir: docs
site_dir: site
theme:
  name: mkdocs
  # no web fonts or highlight.js from a CDN: the site reads offline
  highlightjs: false
use_directory_urls: false
strict: true
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
hooks:
  - docs_hooks/benchmarks.py
  - docs_hooks/tables.py
markdown_extensions:
  - tables
  - toc:
      permalink: true

nav:
  - Home: index.md
  - Getting started: getting_started.md
  - The three layers: layers.md
  - Tutorials:
      - Register your own hand: tutorials/register_your_own_hand.md
      - Make a grasp stream: tutorials/make_a_stream.md
      - Train and generate: tutorials/train_and_generate.md
      - Write your own strategy: tutorials/write_your_own_strategy.md
  - Hands:
      - The hand model: hand_model.md
      - Plugins: plugins.md
  - Data layer:
      - Objects: objects.md
      - Data format: data.md
  - Algorithm layer:
      - The grasp model: model.md
      - Continual learning: continual.md
      - Metrics: metrics.md
  - Application layer:
      - "The closed loop: nicag run": run.md
      - Simulation: simulation.md
      - Contact: contact.md
      - Judging grasps: evaluation.md
  - Reference:
      - CLI reference: cli.md
      - Python API: api.md
      - Run and dataset folders: runs.md
      - Scaling out: scaling.md
      - Paper-to-code map: paper_map.md
      - Benchmark results: benchmarks.md
