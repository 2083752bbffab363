# The documentation site: `pip install -e ".[docs]" && mkdocs build --strict` (.ci/run does both).
# Diátaxis layout; add ONE nav line per page, and only for a file that exists under docs/.
site_name: leaderid
site_description: Hiding the leader of a multi-robot team — simulator, training and a human-study site
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.indexes
    - navigation.sections
    - content.code.copy
    - search.suggest
markdown_extensions:
  - admonition
  - attr_list
  - def_list
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.snippets:
      base_path: [.]
      check_paths: true
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            show_source: false
            docstring_style: sphinx
            show_root_heading: true
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Home: index.md
  - Tutorial:
      - tutorial/index.md
      - tutorial/first-study.md
  - How-to guides:
      - how-to/index.md
      - how-to/study-file.md
      - how-to/monitor-and-export.md
      - how-to/mturk.md
      - how-to/train-a-team.md
      - how-to/reproduce.md
      - how-to/ray-sweep.md
      - how-to/deploy.md
      - how-to/prolific.md
      - how-to/backup.md
      - how-to/own-controller.md
      - how-to/probe-trials.md
  - Reference:
      - reference/index.md
      - reference/cli.md
      - reference/study-file.md
      - reference/settings.md
      - reference/exports.md
      - reference/participant-api.md
      - reference/python-sim.md
  - Explanation:
      - explanation/index.md
      - explanation/task-and-methods.md
      - explanation/study-site.md
      - explanation/truth-on-the-server.md
      - explanation/limitations.md
  - Results:
      - results/index.md
      - results/methods.md
      - results/bundled-chain.md
      - results/shortfalls.md
      - results/frontier.md
      - results/observers.md
      - results/whitebox.md
      - results/table1.md
      - results/timings.md
      - results/benchmarks.md
      - benchmarks.md
      - results/probe.md
