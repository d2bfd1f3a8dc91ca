# Checks to run before every commit (CONTRIBUTING.md "Lint"): `pre-commit install` once,
# or `pre-commit run --all-files` by hand.  The same rules as scripts/lint and the linter
# tests, on the staged files only; scripts/lint and ./scripts/test stay the reference.
# Every hook runs the venv's tools (scripts/setup-venv installs them, the same versions
# the tests use), so nothing is downloaded at commit time and no rev drifts from the venv.
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check --fix (pyproject.toml [tool.ruff.lint])
        entry: .venv/bin/ruff check --fix --force-exclude
        language: system
        types_or: [python, pyi]
        require_serial: true
      - id: ruff-complexity
        name: ruff C901 (no function of the package over complexity 15)
        entry: .venv/bin/ruff check --select C901 --force-exclude
        language: system
        files: ^braitenberg_ros/
        types_or: [python, pyi]
        require_serial: true
      - id: ruff-format
        name: ruff format (100 columns, double quotes; pyproject.toml [tool.ruff.format])
        entry: .venv/bin/ruff format --force-exclude
        language: system
        types_or: [python, pyi]
        require_serial: true
      - id: spdx-header
        name: SPDX licence line on every Python file
        entry: .venv/bin/python scripts/spdx_headers.py
        language: system
        types: [python]
        pass_filenames: false
      - id: ros-marks
        name: pytest.mark.ros on every test that needs ROS
        entry: .venv/bin/python scripts/ros_marks.py
        language: system
        files: ^test/
        types: [python]
        pass_filenames: false
      - id: private-imports
        name: no private name taken from another module
        entry: .venv/bin/python -m pytest -q -p no:cacheprovider test/test_private_imports.py
        language: system
        files: ^braitenberg_ros/
        types: [python]
        pass_filenames: false
      - id: mypy
        name: mypy on the pure layers (pyproject.toml [tool.mypy])
        entry: .venv/bin/python -m mypy
        language: system
        files: ^braitenberg_ros/(model|engines|theory|bags|analysis)/
        types: [python]
        pass_filenames: false
        stages: [pre-push]  # 20-40 s: before a push, not every commit
