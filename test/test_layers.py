# SPDX-License-Identifier: Apache-2.0
"""Layers import only downward (design.md): checked on the source, module by module."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "braitenberg_ros"

#: layer -> the package-internal layers it may import (besides itself)
ALLOWED = {
    "model": set(),
    "engines": {"model"},
    "theory": {"model"},
    "bags": {"model"},  # bags: model.yaml_io, the one untrusted-YAML reader
    "nodes": {"model", "bags", "engines"},
    "analysis": {"model", "engines", "theory", "bags"},
    "sweeps": {"model", "engines", "theory", "analysis"},
    "cli": {"model", "engines", "theory", "bags", "nodes", "analysis", "sweeps", "testing"},
    "testing": {"model", "engines", "bags", "nodes", "analysis"},
}
NO_RCLPY = {"model", "engines", "theory", "analysis", "sweeps"}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    rel = path.relative_to(PKG.parent).with_suffix("").parts
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = list(rel[: len(rel) - node.level])
                mod = ".".join(base + ([node.module] if node.module else []))
                names.add(mod)
                if not node.module:
                    names.update(f"{mod}.{a.name}" for a in node.names)
            elif node.module:
                names.add(node.module)
    return names


def _layer(path: Path) -> str:
    parts = path.relative_to(PKG).parts
    return parts[0] if len(parts) > 1 else path.stem


FILES = [p for p in sorted(PKG.rglob("*.py")) if _layer(p) in ALLOWED]


@pytest.mark.parametrize("path", FILES, ids=[str(p.relative_to(PKG)) for p in FILES])
def test_imports_point_down(path: Path) -> None:
    layer = _layer(path)
    for name in _imports(path):
        if name.split(".")[0] == "rclpy" or name.split(".")[0].endswith("_msgs"):
            assert layer not in NO_RCLPY, f"{path.name} ({layer}) imports {name}"
        parts = name.split(".")
        if parts[0] == "braitenberg_ros" and len(parts) > 1 and parts[1] in ALLOWED:
            target = parts[1]
            assert target == layer or target in ALLOWED[layer], (
                f"{path.relative_to(PKG)} ({layer}) imports {name} ({target})"
            )


@pytest.mark.slow
def test_model_engines_theory_analysis_import_without_rclpy() -> None:
    code = (
        "import sys, braitenberg_ros.model, braitenberg_ros.engines, braitenberg_ros.theory, "
        "braitenberg_ros.analysis; "
        "bad = [m for m in sys.modules if m == 'rclpy' or m.startswith('braitenberg_ros.nodes')]; "
        "sys.exit(', '.join(bad) or 0)"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


#: nodes/ subpackage (or shared module) -> the nodes/ rooms it may import (besides itself).
#: The shared modules (topics, qos, params, spin, ...) are open to every room and import only
#: protocol/; a room never imports another room's helpers, and protocol/ imports no node.
NODE_ROOMS = {
    "protocol": set(),
    "simulator": {"protocol"},
    "recorder": {"protocol"},
    "controller": {"protocol"},
    "visualizer": {"protocol"},
    "runner": {"protocol", "simulator", "recorder", "controller"},
}
NODE_FILES = sorted((PKG / "nodes").rglob("*.py"))


def _room(parts: list[str]) -> str:
    return parts[0] if parts else ""


@pytest.mark.parametrize("path", NODE_FILES, ids=[str(p.relative_to(PKG)) for p in NODE_FILES])
def test_node_rooms_import_only_what_they_may(path: Path) -> None:
    rel = path.relative_to(PKG / "nodes")
    room = rel.parts[0] if len(rel.parts) > 1 else rel.stem
    for name in _imports(path):
        parts = name.split(".")
        if parts[:2] != ["braitenberg_ros", "nodes"] or len(parts) < 3:
            continue
        target = parts[2]
        if target not in NODE_ROOMS or target == room:
            continue  # a shared module, or the room itself
        assert target in NODE_ROOMS.get(room, {"protocol"}), (
            f"nodes/{rel} ({room}) imports {name}: the {target} room is not open to it"
        )
