site_name: icp_rl
site_description: Invariant Causal Prediction and causal state abstractions for block MDPs
docs_dir: docs
site_dir: build/site
theme:
  name: readthedocs
nav:
  - Getting started: index.md
  - Linear ICP: icp.md
  - More ICP: icp_more.md
  - Reinforcement learning: rl.md
  - Neural MISA: neural.md
  - Command line: cli.md
  - API reference: api.md
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          options:
            docstring_style: numpy
            show_source: false
            heading_level: 3
