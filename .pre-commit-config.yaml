# pre-commit install   # then these run on every commit; CI runs them on the whole tree:
# pre-commit run --all-files
#
# Local hooks on the tools of the dev extra (pip install -e ".[dev]"): no hook environment to
# download, so they run offline and with the same versions as the rest of the toolchain.
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: ruff check --force-exclude
        language: system
        types_or: [python, pyi]
        require_serial: true
      - id: ruff-format
        name: ruff format
        entry: ruff format --force-exclude
        language: system
        types_or: [python, pyi]
        require_serial: true
      - id: mypy
        name: mypy (envs, filters, agents)
        # the packages as a whole, whatever files changed: mypy follows their imports anyway
        entry: mypy envs filters agents
        language: system
        types_or: [python, pyi, toml]
        pass_filenames: false
        require_serial: true
