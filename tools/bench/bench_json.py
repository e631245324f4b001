"""out/bench.json: every benchmark merges its own key, the others are kept."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
BENCH_FILE = ROOT / "out" / "bench.json"


def merge(key: str, value: Any) -> Path:
    """Write ``value`` under ``key`` in out/bench.json; returns the file."""
    doc = json.loads(BENCH_FILE.read_text()) if BENCH_FILE.exists() else {}
    doc[key] = value
    BENCH_FILE.parent.mkdir(parents=True, exist_ok=True)
    BENCH_FILE.write_text(json.dumps(doc, indent=2) + "\n")
    return BENCH_FILE
