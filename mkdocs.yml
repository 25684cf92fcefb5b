site_name: nsrl
site_description: Reinforcement learning in non-stationary environments (TDE + OGD and baselines)
docs_dir: docs
exclude_docs: |
  _hooks/
hooks:
  - docs/_hooks/repo_links.py
theme:
  name: material
  font: false  # no web fonts: the site reads offline
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - tables
  - toc:
      permalink: true
  - admonition
  - pymdownx.superfences
  - pymdownx.arithmatex:
      generic: true
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Home: index.md
  - Environments:
      - The env framework: envs/framework.md
      - Nav2D: envs/nav2d.md
      - DroneWind: envs/drone.md
      - Minitaur: envs/minitaur.md
      - How Minitaur got its motors: history/minitaur.md
  - Method:
      - TDE: tde.md
      - Sliding-window OGD: ogd.md
      - Agents: agents.md
      - LILAC: baselines/lilac.md
      - SLAC: baselines/slac.md
      - lstm-sac: baselines/lstm_sac.md
  - Using nsrl:
      - Runs: runs.md
      - Reproducing the paper: reproduce.md
      - Performance: performance.md
      - Contributing: contributing.md
  - Results:
      - All results: results/index.md
      - Baselines: baselines/results.md
      - tde-ogd on Nav2D: results/nav2d_tde.md
      - sac vs oracle, Nav2D: results/nav2d_sac_vs_oracle.md
      - sac vs oracle, DroneWind: results/drone_sac_vs_oracle.md
      - sac vs oracle, Minitaur: results/minitaur_sac_vs_oracle.md
      - make demo: results/demo.md
