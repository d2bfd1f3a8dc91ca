# SPDX-License-Identifier: Apache-2.0
"""The one error type of bad scenario input (file, YAML text, parameter value)."""

from __future__ import annotations

__all__ = ["ScenarioError"]


class ScenarioError(ValueError):
    """A scenario that cannot be used; the message names file, key, value and what is allowed."""
