# SPDX-License-Identifier: Apache-2.0
"""A ROS 2 parameters file as one node sees it: rcl's section matching and merge order.

A parameters file maps node names to ``ros__parameters`` blocks; nested maps above the
block are namespaces (``/ns: {sim: {ros__parameters: ...}}`` is node ``/ns/sim``).  A node
takes the parameters of every section whose name matches its fully qualified name, in file
order, a later section overriding an earlier one (measured with rclpy on Jazzy):

* a name without a leading ``/`` gets one (``sim`` is ``/sim``, not ``/ns/sim``);
* ``/**`` stands for any number of namespace levels, ``/*`` for exactly one name
  (``/**`` matches every node, ``/*`` every node in the root namespace, ``/**/sim`` every
  node called ``sim``, ``/ns/*`` every node in ``/ns``), as rclcpp's ``wildcard_to_regex``;
* a name may hold only letters, digits and ``_`` besides the wildcards (rcl refuses others).

Nested maps inside the block become dotted parameter names (``stimulus.amplitude``).
"""

from __future__ import annotations

import logging
import re
from collections.abc import Mapping
from typing import Any

from .errors import ScenarioError

__all__ = [
    "KNOWN_NODES",
    "flatten",
    "nest",
    "node_matches",
    "node_parameters",
    "params_files",
    "split_fqn",
]

_log = logging.getLogger(__name__)

#: The package's nodes: a section that matches none of them (in the node's namespace) is
#: reported, since its parameters reach no node of a run.
KNOWN_NODES = ("simulator", "controller", "recorder", "visualizer")
_TOKEN = re.compile(r"[A-Za-z0-9_]+|\*|\*\*")
_PARAMS = "ros__parameters"


def flatten(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested mapping -> dotted keys (``{"a": {"b": 1}}`` -> ``{"a.b": 1}``)."""
    flat: dict[str, Any] = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(flatten(value, name + "."))
        else:
            flat[name] = value
    return flat


def nest(flat: Mapping[str, Any]) -> dict[str, Any]:
    """Dotted keys -> nested mapping, the inverse of :func:`flatten`."""
    tree: dict[str, Any] = {}
    for key, value in flat.items():
        node = tree
        *heads, last = key.split(".")
        for h in heads:
            node = node.setdefault(h, {})
        node[last] = value
    return tree


def split_fqn(fqn: str) -> tuple[str, str]:
    """(namespace, name) of a fully qualified node name: ``/a/b/sim`` -> (``/a/b``, ``sim``)."""
    if not fqn.startswith("/") or fqn.endswith("/") or "//" in fqn:
        raise ValueError(f"node {fqn!r}: a fully qualified node name is '/ns/name' or '/name'")
    ns, _, name = fqn.rpartition("/")
    return ns or "/", name


def node_matches(section: str, fqn: str) -> bool:
    """Whether the parameters-file section name ``section`` applies to node ``fqn``."""
    name = section if section.startswith("/") else "/" + section
    parts = [re.escape(t) if t not in ("*", "**") else t for t in name.split("/")[1:]]
    pattern = "".join(
        "(/[A-Za-z0-9_]+)*" if t == "**" else "/[A-Za-z0-9_]+" if t == "*" else "/" + t
        for t in parts
    )
    return re.fullmatch(pattern, fqn) is not None


def _sections(doc: Mapping[str, Any], where: str) -> list[tuple[str, Mapping[str, Any]]]:
    """Every (node name, ros__parameters block) of the file, in file order."""
    out: list[tuple[str, Mapping[str, Any]]] = []

    def walk(name: str, body: Any) -> None:
        if not isinstance(body, Mapping) or not body:
            raise ScenarioError(f"{where}: section '{name}' must hold '{_PARAMS}'")
        if _PARAMS in body:
            if any(not _TOKEN.fullmatch(t) for t in name.split("/")[1:]):
                raise ScenarioError(
                    f"{where}: section '{name}': a node name holds only letters, digits and "
                    "'_' between '/' (and the wildcards '*', '**'), as rcl requires"
                )
            extra = sorted(set(body) - {_PARAMS})
            if extra:
                raise ScenarioError(
                    f"{where}: section '{name}': unknown key(s) {extra} next to '{_PARAMS}'"
                )
            params = body[_PARAMS]
            if not isinstance(params, Mapping):
                raise ScenarioError(f"{where}: '{name}.{_PARAMS}' must be a mapping")
            out.append((name, params))
            return
        for key, sub in body.items():
            walk(f"{name.rstrip('/')}/{key.strip('/')}", sub)

    for key, body in doc.items():
        walk(key if key.startswith("/") else "/" + key, body)
    return out


def node_parameters(doc: Any, node: str, where: str, *, warn: bool = True) -> dict[str, Any]:
    """Return the dotted parameters that node ``node`` (fully qualified) takes from a file.

    Parameters
    ----------
    doc : Any
        The file's data (:func:`~braitenberg_ros.model.yaml_io.load_untrusted`).
    node : str
        Fully qualified node name, e.g. ``/simulator`` or ``/robot1/simulator``.
    where : str
        The file, for the messages.

    Returns
    -------
    dict
        Dotted name -> value, from the matching sections merged in file order.  Sections
        that match none of :data:`KNOWN_NODES` in the node's namespace are logged as a
        warning (their parameters reach no node of the package), unless ``warn`` is False.

    Raises
    ------
    ScenarioError
        For a file that is not a parameters file (naming ``where`` and the section).
    """
    if not isinstance(doc, Mapping) or not doc:
        raise ScenarioError(
            f"{where}: a scenario is a ROS 2 parameters file: "
            "{'/**': {'ros__parameters': {...}}}"
        )
    ns, _ = split_fqn(node)
    known = [f"{ns.rstrip('/')}/{n}" for n in KNOWN_NODES]
    flat: dict[str, Any] = {}
    for name, params in _sections(doc, where):
        if warn and not any(node_matches(name, k) for k in known):
            _log.warning(
                "%s: section '%s' applies to none of the nodes %s; its parameters are ignored",
                where,
                name,
                ", ".join(known),
            )
        if node_matches(name, node):
            flat.update(flatten(params))
    return flat


def params_files(argv: list[str]) -> list[str]:
    """Return the ``--params-file FILE`` arguments of a ROS command line, in order.

    Only inside ``--ros-args`` sections (up to ``--`` or the next ``--ros-args``), as rcl
    reads them.
    """
    out: list[str] = []
    ros = False
    it = iter(argv)
    for arg in it:
        if arg == "--ros-args":
            ros = True
        elif arg == "--":
            ros = False
        elif ros and arg == "--params-file":
            path = next(it, None)
            if path is not None:
                out.append(path)
    return out
