#!/usr/bin/env python3
# SPDX-License-Identifier: Apache-2.0
"""Write the braitenberg Foxglove layout for robots in ROS namespaces.

A Foxglove layout names absolute topics and cannot template a namespace, so the shipped
``braitenberg.json`` shows the un-namespaced robot.  This script rewrites it for the
robots of a namespaced bag (or live system)::

    python3 namespace_layout.py /robot1 > robot1.json
    python3 namespace_layout.py /robot0 /robot1 -o two_robots.json

Every topic of the layout moves into each namespace (the 3D panel shows all robots, the
plots and the episode panel the first); the robot model of each comes from its
``<ns>/robot_description`` topic (a URDF layer: only ``/robot_description`` is picked up by
itself), and the 3D panel follows ``<prefix>odom`` of the first robot (one robot) or
``map`` (several; the simulator publishes ``map -> <prefix>odom``).  Standard library only.
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
from pathlib import Path
from typing import Any

LAYOUT = Path(__file__).resolve().with_name("braitenberg.json")
VIEW = "3D!braitenberg"


def _ns(namespace: str) -> str:
    name = namespace.strip("/")
    if not name or any(not part.replace("_", "").isalnum() for part in name.split("/")):
        raise ValueError(
            f"namespace {namespace!r}: must be like /robot1 (letters, digits, "
            "'_', separated by '/')"
        )
    return "/" + name


def namespaced_layout(
    namespaces: list[str], layout: dict[str, Any] | None = None
) -> dict[str, Any]:
    """Return ``layout`` (default: the shipped one) with its topics in ``namespaces``."""
    base = copy.deepcopy(layout if layout is not None else json.loads(LAYOUT.read_text()))
    spaces = [_ns(n) for n in namespaces]
    if not spaces:
        raise ValueError("give at least one namespace, e.g. /robot1")
    panels = base["configById"]
    view = panels[VIEW]
    topics = {}
    for ns in spaces:
        for topic, settings in view["topics"].items():
            if topic != "/robot_description":
                topics[ns + topic] = copy.deepcopy(settings)
        view["layers"][f"urdf{ns.replace('/', '_')}"] = {
            "layerId": "foxglove.Urdf",
            "instanceId": f"urdf{ns.replace('/', '_')}",
            "label": f"{ns} robot",
            "visible": True,
            "sourceType": "topic",
            "topic": f"{ns}/robot_description",
            "framePrefix": "",
            "displayMode": "visual",
            "order": 2,
        }
    view["topics"] = topics
    view["followTf"] = spaces[0].strip("/") + "/odom" if len(spaces) == 1 else "map"
    first = spaces[0]
    for key, panel in panels.items():
        if key.startswith("Plot!"):
            for path in panel["paths"]:
                path["value"] = first + path["value"]
            panel["title"] = f"{panel['title']} ({first})"
        elif key.startswith("RawMessages!"):
            panel["topicPath"] = first + panel["topicPath"]
    return base


def main(argv: list[str] | None = None) -> int:
    """Command line: namespaces -> the layout on stdout or ``-o FILE``."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("namespaces", nargs="+", help="robot namespaces, e.g. /robot1")
    ap.add_argument("-o", "--output", type=Path, help="file to write (default stdout)")
    a = ap.parse_args(argv)
    try:
        text = json.dumps(namespaced_layout(a.namespaces), indent=2) + "\n"
    except ValueError as exc:
        print(f"namespace_layout: {exc}", file=sys.stderr)
        return 2
    if a.output is None:
        sys.stdout.write(text)
    else:
        a.output.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
