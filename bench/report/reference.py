"""The published numbers the report sets beside ours (the paper's Table 1, the Kuemmerle et al.
relation errors, OpenSLAM GMapping measured on the 2-core development machine, 2026-12), read from ``reference.toml`` beside this file."""
from __future__ import annotations

import tomllib
from pathlib import Path

_REF = tomllib.loads((Path(__file__).with_name("reference.toml")).read_text())

PAPER_TABLE1: dict[str, dict[str, float]] = _REF["paper_table1"]  # mapping time (s) of the paper's Table 1
PUBLISHED_REAL: dict[str, dict[str, str]] = _REF["published_real"]  # Kuemmerle et al. 2009
GMAPPING_30: dict[str, dict[str, str]] = _REF["gmapping_30"]  # OpenSLAM GMapping, 30 particles, the C++ build measured on the 2-core development machine, 2026-12
