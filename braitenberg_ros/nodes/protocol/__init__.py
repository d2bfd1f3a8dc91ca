# SPDX-License-Identifier: Apache-2.0
"""What the nodes say to each other beyond the data: readiness, the stop order, episode messages."""
