# The project's documentation site: `mkdocs serve` to browse, `mkdocs build --strict` to check
# (tests/test_docs.py does). The API pages are read from the source statically: nothing is imported.
site_name: jaxbed
site_description: Differentiable CFD-DEM for gas-fluidized beds of fine adhesive powders, in JAX
docs_dir: docs
site_dir: site
strict: true

theme:
  name: material
  font: false
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - toc.follow

nav:
  - Home: index.md
  - The model: model.md
  - Scenes: scenes.md
  - Parameter studies: studies.md
  - Ensembles: ensembles.md
  - Gradients through beds: gradients.md
  - Softer particles: softening.md
  - One bed over many devices: decomposition.md
  - Outputs and ParaView: outputs.md
  - Measured facts: facts.md
  - Architecture: architecture.md
  - Notebooks:
      - Single collisions: notebooks/01_single_collisions.ipynb
      - A fluidized bed: notebooks/02_fluidized_bed.ipynb
      - Parameter studies: notebooks/03_parameter_studies.ipynb
      - Bubbles and the jet: notebooks/04_bubbles_and_jet.ipynb
      - Differentiable beds: notebooks/05_differentiable_beds.ipynb
      - Softer particles: notebooks/06_softer_particles.ipynb
  - API reference: api.md

validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    unrecognized_links: warn

plugins:
  - search
  - mkdocs-jupyter:
      include: ["*.ipynb"]
      execute: false
      cache: false
      include_source: true
      ignore_h1_titles: true
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            allow_inspection: false
            force_inspection: false
            docstring_style: null
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_submodules: true
            show_if_no_docstring: false
            members_order: source
            filters: ["!^_"]
            heading_level: 2
            separate_signature: true
            show_signature_annotations: false

markdown_extensions:
  - toc:
      permalink: true
  - admonition
  - tables
  - attr_list
  - md_in_html
  - pymdownx.details
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.arithmatex:
      generic: true

# Equations become MathML when the site is built (docs/hooks/mathml.py): the pages need no
# script and no network to show them. With the theme's web fonts off, nothing is fetched.
hooks:
  - docs/hooks/mathml.py
exclude_docs: |
  hooks/
