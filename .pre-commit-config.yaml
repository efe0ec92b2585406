# pre-commit install: on every commit, the checks .ci/run makes before the tests.
# The hooks run the tools of the project's own venv (pip install -e ".[lint]"): the versions are
# the `lint` extra's, pinned in pyproject.toml, and mypy needs torch and TorchRL installed
# to check their types.
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: ruff check --force-exclude
        language: system
        types_or: [python, pyi]
      - id: ruff-format
        name: ruff format
        entry: ruff format --force-exclude
        language: system
        types_or: [python, pyi]
      - id: mypy
        name: mypy
        entry: mypy
        language: system
        types: [python]
        pass_filenames: false
