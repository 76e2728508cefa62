site_name: lossympc
site_description: Model predictive control over lossy networks, with certified invariant sets
docs_dir: docs
site_dir: site
strict: true
# links to page.html, so that site/index.html reads offline from the file system too
use_directory_urls: false
# broken links and anchors are warnings, hence errors under strict
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
# docs/_hooks holds the build's generators (CLI reference, dropout figure), not pages
exclude_docs: |
  _hooks/

theme:
  name: material
  features:
    - content.code.copy
    - navigation.sections
    - navigation.top
    - toc.follow

hooks:
  - docs/_hooks/generate.py

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.highlight
  - pymdownx.superfences

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            # Sphinx roles (:func:`...`) of the docstrings as links (docs/_hooks/sphinx_roles.py)
            extensions:
              - docs/_hooks/sphinx_roles.py
            docstring_style: numpy
            # the docstrings of most modules are prose, not numpydoc sections yet: render
            # them as they are, without warnings for what they do not document
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false
            show_signature_annotations: true
            separate_signature: true
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            members_order: source
            filters: ["!^_"]
            merge_init_into_class: true
            heading_level: 3

nav:
  - Home: index.md
  - Concepts: concepts.md
  - Tutorials:
      - Bring your own system: tutorials/own-system.md
      - Design for a lossy link: tutorials/lossy-link.md
      - Campaigns and clusters: tutorials/campaign.md
      - The quadrotor cascade: tutorials/quadrotor.md
  - Over a network: network.md
  - Results files: results.md
  - Reference:
      - Command line: cli.md
      - Scenario schema: scenario-schema.md
      - API:
          - Sets: api/sets.md
          - Design: api/control.md
          - Network: api/network.md
          - Scenarios: api/scenarios.md
          - Simulation: api/sim.md
      - Decisions: decisions.md
