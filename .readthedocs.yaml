# Read the Docs: the site `make docs` builds (docs/conf.py, strict), published at the
# Documentation address of pyproject.toml once the project is registered there.
# The gallery runs at build time: it needs the [derive] extra and a C compiler (the
# 4 + 3 robot's kernels) and MuJoCo, as `make docs` does.
version: 2
build:
  os: ubuntu-24.04
  tools:
    python: "3.11"
python:
  install:
    - method: pip
      path: .
      extra_requirements: [test, derive, docs]
sphinx:
  configuration: docs/conf.py
  fail_on_warning: true
