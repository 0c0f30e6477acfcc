#!/usr/bin/env python3
"""Summarise a testbed .rrd as JSON, for crates/recorder/tests/rrd_roundtrip.rs and tests/rerun_output.rs.

Usage: read_rrd.py FILE.rrd

Needs the Rerun Python SDK matching the Rust
crate: `python3 -m pip install rerun-sdk==0.36.3`. Runs `rerun rrd verify FILE` (through
`python -m rerun`, so the CLI need not be on PATH), then reads every chunk and prints one JSON
object on stdout:

  {"rerun_version": "0.36.3", "verified": true, "verify_output": "...", "recordings": 1,
   "blueprints": 1, "bytes": 123,
   "entities": {"/world/camera": {"static_rows": 0, "temporal_rows": 90,
                                  "timelines": ["sim_time"], "sim_time_ns": [0, 2970000000],
                                  "components": [...]}, ...}}

Exit status 2 when the SDK is missing, 3 when `rerun rrd verify` rejects the file.
"""

import json
import os
import subprocess
import sys


def main() -> int:
    if len(sys.argv) != 2:
        print(__doc__, file=sys.stderr)
        return 1
    path = sys.argv[1]
    try:
        import pyarrow as pa
        import rerun
        from rerun.experimental import RrdReader
    except ImportError as err:
        print(f"rerun SDK not importable ({err}); install it with "
              "`python3 -m pip install rerun-sdk==0.36.3`", file=sys.stderr)
        return 2

    verify = subprocess.run([sys.executable, "-m", "rerun", "rrd", "verify", path],
                            capture_output=True, text=True)
    if verify.returncode != 0:
        print(f"`rerun rrd verify {path}` failed ({verify.returncode}):\n"
              f"{verify.stdout}\n{verify.stderr}", file=sys.stderr)
        return 3

    reader = RrdReader(path)
    entities = {}
    for chunk in reader.stream():
        e = entities.setdefault(chunk.entity_path, {
            "static_rows": 0, "temporal_rows": 0, "components": set(),
            "timelines": set(), "sim_time_ns": None, "series_names": None,
        })
        e["static_rows" if chunk.is_static else "temporal_rows"] += chunk.num_rows
        e["timelines"].update(chunk.timeline_names)
        batch = chunk.to_record_batch()
        for field, column in zip(batch.schema, batch.columns):
            if (field.metadata or {}).get(b"rerun:kind") == b"data":
                e["components"].add(field.name)
            if field.name == "sim_time" and len(column) > 0:
                ns = [v for v in column.cast(pa.int64()).to_pylist() if v is not None]
                if ns:
                    lo, hi = min(ns), max(ns)
                    if e["sim_time_ns"] is not None:
                        lo, hi = min(lo, e["sim_time_ns"][0]), max(hi, e["sim_time_ns"][1])
                    e["sim_time_ns"] = [lo, hi]
            if field.name == "SeriesLines:names" and len(column) > 0:
                e["series_names"] = column.to_pylist()[-1]

    for e in entities.values():
        e["components"] = sorted(e["components"])
        e["timelines"] = sorted(e["timelines"])

    print(json.dumps({
        "rerun_version": rerun.__version__,
        "verified": True,
        "verify_output": (verify.stdout + verify.stderr).strip(),
        "recordings": len(reader.recordings()),
        "blueprints": len(reader.blueprints()),
        "bytes": os.path.getsize(path),
        "entities": entities,
    }, sort_keys=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
