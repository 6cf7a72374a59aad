"""The service's input limits: every number and size a client can send is bounded here.

The API schemas (and so the OpenAPI document) use these, and ``build_config`` applies the
layout limits to definitions that do not come through the API (``DISPATCH_DEFAULT_WAREHOUSE``).

* ``MAX_EPOCH`` fits a 32-bit database integer; ``MAX_MINUTES`` (about 19 years of minutes)
  keeps float minutes exact to well below the engine's tolerances.
* Layouts: building one computes every shortest path (time and memory grow with n², about
  2 s and 15 MB for 500 nodes on one loaded core), so inline layouts are capped at
  ``MAX_LAYOUT_NODES`` nodes and ``MAX_LAYOUT_EDGES`` edges; the presets have 100 and 198.
* Ids: 1-64 characters of letters, digits and ``_ . : -``; a warehouse id (it appears in
  URLs) must start with a letter or digit, so ``.``, ``..`` and anything with a slash are refused.
"""

from __future__ import annotations

MAX_EPOCH = 1_000_000_000
MAX_MINUTES = 10_000_000.0
MAX_OFFSET = 1_000_000_000
MAX_PAGE = 500

MAX_LAYOUT_NODES = 500
MAX_LAYOUT_EDGES = 2_000
MAX_NODE_ID = MAX_LAYOUT_NODES - 1
MAX_EDGE_LENGTH = 1_000.0
MAX_EDGE_MINUTES = 60.0
MAX_EPOCH_MINUTES = 1_440.0
MAX_HORIZON_MINUTES = 10_080.0

MAX_FLEET = 200
MAX_ORDERS_PER_EPOCH = 2_000

ID_PATTERN = r"^[A-Za-z0-9_.:-]+$"
WAREHOUSE_ID_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_.:-]{0,63}$"
