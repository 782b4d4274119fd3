# The documentation site: `pip install -e ".[docs]"`, then `mkdocs build --strict` (CI) or
# `mkdocs serve`. Pages are docs/*.md; docs/hooks.py publishes the notebooks, includes the
# README's generated tables and turns links to repository files outside docs/ into paths.
site_name: corerl-jax
site_description: JAX experiments for control-regularized RL (CORE-RL, Cheng et al., ICML 2019)
docs_dir: docs
strict: true
exclude_docs: |
  make_tables.py
  hooks.py
theme:
  name: material
  features: [navigation.sections, content.code.copy]
validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    unrecognized_links: warn
hooks:
  - docs/hooks.py
markdown_extensions:
  - admonition
  - tables
  - toc: {permalink: true}
  - pymdownx.superfences
  - pymdownx.arithmatex: {generic: true}
plugins:
  - search
  - mkdocs-jupyter:
      # rendered from the committed .ipynb files (outputs cleared); executing them takes
      # minutes each: CORERL_DOCS_EXECUTE=true mkdocs build renders them with outputs
      execute: !ENV [CORERL_DOCS_EXECUTE, false]
      include: ["notebooks/*.ipynb"]
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            # the signatures carry the types; the docstrings say what each parameter means
            docstring_options: {warn_missing_types: false, warn_unknown_params: false}
            show_root_heading: true
            show_root_full_path: true
            show_source: false
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            filters: ["!^_"]
nav:
  - Home: index.md
  - User guide:
      - sweep.md
      - results.md
      - configs.md
      - learners.md
      - lambda_rules.md
      - priors.md
      - stability.md
      - extending.md
      - car_following.md
      - torcs.md
      - scale.md
      - performance.md
  - Notebooks:
      - notebooks/01_quickstart.ipynb
      - notebooks/02_lambda_tradeoff.ipynb
      - notebooks/03_stability.ipynb
      - notebooks/04_car_following.ipynb
      - notebooks/05_prior_quality.ipynb
      - notebooks/06_your_own_system.ipynb
  - API reference: api.md
  - changelog.md
