site_name: edd-sim
site_description: Simulation-in-the-loop scenes and evaluation for EDD, the dual-branch continual learner of social appropriateness.
docs_dir: docs
site_dir: out/site
strict: true
hooks:
  - scripts/mkdocs_hooks.py
exclude_docs: |
  results/
theme:
  name: material
  features: [navigation.sections, content.code.copy]
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            show_root_heading: true
            show_root_full_path: false
            show_source: false
            show_signature_annotations: true
            heading_level: 3
markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
validation:
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn
nav:
  - Home: index.md
  - The two commands and the demo: demo.md
  - Architecture: architecture.md
  - Scenes:
      - Writing your own domain: scenes.md
      - Scenes and datasets: scenes-and-datasets.md
      - Use a rendered sequence in your own code: interop.md
      - The look, materials and light: look.md
      - Realism against real frames: realism.md
      - Simulated raters: raters.md
  - Learning:
      - Training and the paper's protocol: training.md
      - Sim pretraining and learning curves: learning.md
      - Continual-learning methods: methods.md
      - The paper's text and its code: paper-text-vs-code.md
      - The paper's claims on several datasets: claims.md
      - Calibration against the paper's tables: calibration.md
  - Evaluating:
      - Segmentation and stress testing: segmentation.md
      - Probing on rendered shifts: probing.md
      - Simulation in the loop: simulation.md
      - Browsing in Rerun: viewer.md
  - Operating:
      - Ray: ray.md
      - Reliability: reliability.md
      - Benchmarks: benchmarks.md
      - Known limits: limits.md
  - Python API: api.md
