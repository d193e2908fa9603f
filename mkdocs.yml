# `make docs` builds this site into site/ (mkdocs build --strict); the API pages are generated
# from the numpydoc docstrings by mkdocstrings' Python handler (static analysis: nothing is imported).
site_name: pnmpc
site_description: Perception-constrained, motor-level NMPC for multirotors on acados
docs_dir: docs
site_dir: site
strict: true
theme:
  name: mkdocs
nav:
  - Home: index.md
  - File formats: formats.md
  - Design notes: design.md
  - Extending pnmpc: extending.md
  - Results on untuned platforms: family-results.md
  - MuJoCo and the rendered camera: mujoco.md
  - Campaigns: campaigns.md
  - API reference:
      - pnmpc: api/pnmpc.md
      - pnmpc.platform: api/platform.md
      - pnmpc.model: api/model.md
      - pnmpc.ocp: api/ocp.md
      - pnmpc.options: api/options.md
      - pnmpc.controller: api/controller.md
      - pnmpc.perception: api/perception.md
      - pnmpc.sim: api/sim.md
      - pnmpc.campaign: api/campaign.md
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            # The records are dataclasses declared with pnmpc._fields.record, whose generated
            # __init__ griffe does not see: their "Parameters" are the fields.
            docstring_options:
              warn_unknown_params: false
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            filters: ["!^_"]
            show_if_no_docstring: false
            merge_init_into_class: true
            separate_signature: true
            show_signature_annotations: true
markdown_extensions:
  - toc:
      permalink: true
  - admonition
  - tables
  - fenced_code
validation:
  links:
    not_found: warn
    anchors: warn
    absolute_links: info
    unrecognized_links: info
