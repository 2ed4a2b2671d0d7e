# The documentation site: `mkdocs build --strict` (CONTRIBUTING.md; .ci/run builds it).  The
# pages are docs/*.md as they are; docs/api/ is the reference generated from the docstrings by
# mkdocstrings.  The site goes to site/ (gitignored).
site_name: constraint_lab
site_description: Prototype position-based-dynamics constraints from their error function.
docs_dir: docs
site_dir: site
strict: true
theme:
  name: mkdocs
nav:
  - Home: index.md
  - Tutorial: tutorial.md
  - Gradients: gradients.md
  - Solver: solver.md
  - Backends: backends.md
  - Report: report.md
  - CI regression: ci.md
  - Standard library: library.md
  - Scenes and simulation: scenes.md
  - Codegen: codegen.md
  - Plugins: plugins.md
  - CLI: cli.md
  - Errors: errors.md
  - Performance: performance.md
  - Architecture: architecture.md
  - Testing: testing.md
  - API reference:
      - Constraints: api/constraint.md
      - Scene and Solver: api/solver.md
      - Reports and simulation: api/report.md
      - Plugins and loading: api/plugins.md
      - Errors: api/errors.md
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: sphinx
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            members_order: source
            filters: ["!^_"]
            extensions:
              - tools/docs_roles.py:SphinxRoles
markdown_extensions:
  - toc:
      permalink: true
  - tables
  - fenced_code
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
