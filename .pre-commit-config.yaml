# The checks of .ci/run that need no build, run before each commit (pip install pre-commit;
# pre-commit install). They use the tools installed on the machine.
repos:
  - repo: local
    hooks:
      - id: cargo-fmt
        name: cargo fmt --check
        entry: cargo fmt --all -- --check
        language: system
        types: [rust]
        pass_filenames: false
      - id: cargo-clippy
        name: cargo clippy -D warnings
        entry: cargo clippy --workspace --all-targets --release -- -D warnings
        language: system
        types: [rust]
        pass_filenames: false
      - id: ruff-format
        name: ruff format --check
        entry: python3 -m ruff format --check
        language: system
        types_or: [python, pyi]
      - id: ruff-check
        name: ruff check
        entry: python3 -m ruff check
        language: system
        types_or: [python, pyi]
      - id: mypy
        name: mypy --strict python/milc
        entry: python3 -m mypy --strict python/milc
        language: system
        types_or: [python, pyi]
        pass_filenames: false
