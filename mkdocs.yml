site_name: warpcage
site_description: Automatic, verified cages for triangle meshes, on the CPU or the GPU, with NVIDIA Warp
docs_dir: docs
site_dir: site  # git-ignored; `mkdocs build --strict` writes it (.ci/run builds it)
theme:
  name: mkdocs
nav:
  - Home: index.md
  - The method and its starts: method.md
  - Command line: cli.md
  - Python API: api.md
  - Deforming a model: deformation.md
  - Nested cages and a distance bound: nested.md
  - Symmetric cages: symmetry.md
  - Many models (batch, Dask): batch.md
  - USD: usd.md
  - Blender add-on: blender.md
  - The report: report.md
  - What inputs do: inputs.md
  - Known limits: limits.md
  - Performance: performance.md
  - The GPU run: gpu.md
  - Architecture: architecture.md
not_in_nav: |
  /benchmarks/
  /smallest_targets/
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            heading_level: 3
markdown_extensions:
  - tables
  - toc:
      permalink: true
