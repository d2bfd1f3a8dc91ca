# SPDX-License-Identifier: Apache-2.0
"""The package installs the ROS way: ros2run resolution after pip install and after colcon build.

ros2cli is not on PyPI, so resolution is checked the way ``ros2 run`` does it:
``ament_index_python.get_package_prefix(pkg)``, then an executable file at
``<prefix>/lib/<pkg>/<name>``.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PKG = "braitenberg_ros"
EXECUTABLES = ("simulator", "controller", "recorder", "visualizer")
SHARED_FILES = (
    "launch/braitenberg.launch.py",
    "launch/braitenberg.launch.xml",
    "foxglove/braitenberg.json",
    "foxglove/namespace_layout.py",
    "rviz/braitenberg.rviz",
)


def resolve(prefix_path: str, name: str) -> Path:
    """Resolve an executable as ros2run does: the ament index's package prefix, then lib/<pkg>/."""
    code = (
        "import os, sys; from ament_index_python import get_package_prefix; "
        f"print(os.path.join(get_package_prefix('{PKG}'), 'lib', '{PKG}', '{name}'))"
    )
    env = dict(os.environ, AMENT_PREFIX_PATH=prefix_path)
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    )
    return Path(out.stdout.strip())


@pytest.mark.ros  # ament_index_python comes with the ROS wheels
@pytest.mark.parametrize("name", EXECUTABLES)
def test_pip_install_puts_executables_where_ros2_run_looks(name: str) -> None:
    exe = resolve(sys.prefix, name)
    assert exe == Path(sys.prefix) / "lib" / PKG / name
    assert exe.is_file() and os.access(exe, os.X_OK)
    target = Path(sys.prefix) / "bin" / f"braitenberg-{name}"
    assert target.is_file() and os.access(target, os.X_OK), "the wrapper's console script"


@pytest.mark.parametrize("shared", SHARED_FILES)
def test_pip_install_puts_launch_files_and_layout_in_share(shared: str) -> None:
    assert (Path(sys.prefix) / "share" / PKG / shared).is_file()


@pytest.mark.slow
@pytest.mark.ros
def test_installed_executable_runs_our_node_code(tmp_path: Path) -> None:
    """The resolved wrapper reaches the node's main: a bad params file fails naming the key."""
    bad = tmp_path / "bad.yaml"
    bad.write_text(
        (ROOT / "config" / "fig2a_additive.yaml")
        .read_text()
        .replace("seed: 7", "seed: 7\n    no_such_key: 1")
    )
    exe = resolve(sys.prefix, "simulator")
    env = dict(os.environ, ROS_DOMAIN_ID="201", ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    proc = subprocess.run(
        [str(exe), "--ros-args", "--params-file", str(bad)],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode != 0
    assert "no_such_key" in proc.stdout + proc.stderr


def test_package_xml_is_format_3_ament_python_with_dependencies() -> None:
    root = ET.parse(ROOT / "package.xml").getroot()
    assert root.get("format") == "3"
    assert root.findtext("name") == PKG
    assert root.find("export/build_type").text == "ament_python"
    deps = {e.text for e in root.findall("exec_depend")}
    for needed in (
        "rclpy",
        "sensor_msgs",
        "geometry_msgs",
        "nav_msgs",
        "std_srvs",
        "rosgraph_msgs",
        "diagnostic_msgs",
        "python3-numpy",
        "python3-scipy",
        "python3-yaml",
        "python3-matplotlib",
    ):
        assert needed in deps, needed
    tests = {e.text for e in root.findall("test_depend")}
    assert {"ament_flake8", "ament_pep257", "python3-pytest"} <= tests


@pytest.mark.slow
@pytest.mark.ros  # resolves through ament_index_python
@pytest.mark.timeout(240)
def test_colcon_build_installs_a_resolvable_package(tmp_path: Path) -> None:
    colcon = shutil.which("colcon", path=str(Path(sys.prefix) / "bin")) or shutil.which("colcon")
    if colcon is None:
        pytest.fail("colcon is a test dependency (colcon-common-extensions) and must be installed")
    src = tmp_path / "ws" / "src" / PKG
    files = subprocess.run(
        ["git", "ls-files", "-co", "--exclude-standard"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    for rel in files:
        if (ROOT / rel).is_file():
            (src / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / rel, src / rel)
    ws = tmp_path / "ws"
    env = dict(os.environ, PATH=f"{Path(sys.prefix) / 'bin'}:{os.environ.get('PATH', '')}")
    proc = subprocess.run(
        [colcon, "build", "--base-paths", "src"],
        cwd=ws,
        env=env,
        capture_output=True,
        text=True,
        timeout=220,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    prefix = ws / "install" / PKG
    assert (ws / "install" / "setup.bash").is_file()
    assert (prefix / "share" / "ament_index" / "resource_index" / "packages" / PKG).is_file()
    assert (prefix / "share" / PKG / "package.xml").is_file()
    assert sorted(p.name for p in (prefix / "share" / PKG / "config").glob("*.yaml"))
    for shared in SHARED_FILES:  # what `ros2 launch braitenberg_ros ...` and Foxglove open
        assert (prefix / "share" / PKG / shared).is_file(), shared
    for name in EXECUTABLES:
        exe = resolve(str(prefix), name)
        assert exe == prefix / "lib" / PKG / name
        assert exe.is_file() and os.access(exe, os.X_OK)
        assert (prefix / "bin" / f"braitenberg-{name}").is_file()
