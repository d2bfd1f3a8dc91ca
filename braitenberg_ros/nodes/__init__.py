# SPDX-License-Identifier: Apache-2.0
"""nodes layer."""
