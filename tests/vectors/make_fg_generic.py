#!/usr/bin/env python3
"""Capture golden vectors of FlightGear's generic-protocol output into tests/vectors/fg-generic/.

One headless FlightGear 2020.3 start (``--fdm=null --aircraft=ufo --enable-freeze``) sends every
protocol at once: seeded generated files (tests/conformance/protogen.py) reading ``/testbed/vec/...``
nodes set with ``--prop:TYPE:/path=value``, plus shipped Protocol/*.xml files, each paired with a
probe channel reporting the exact values of its nodes. Each vector is ``NAME.xml`` (the protocol
file) and ``NAME.json`` (values, FlightGear's datagram in hex, counts).

    python tests/vectors/make_fg_generic.py [--seed 7] [--count 30] [--fg-home DIR]

Costs one FlightGear start (seconds with a warm FG_HOME, up to ~2 min to build the nav cache).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from tests.conformance.capture import fg_package_version  # noqa: E402
from tests.conformance.generic_run import COUNT, SEED, Vector, capture_generic  # noqa: E402

OUT = ROOT / "tests" / "vectors" / "fg-generic"


def vector_json(v: Vector) -> dict[str, object]:
    counts = Counter(v.records)
    record = counts.most_common(1)[0][0] if counts else b""
    return {
        "name": v.name,
        "source": v.source,
        "protocol": f"{v.name}.xml",
        "direction": "output",
        "values": v.values,
        "prop_options": list(v.prop_options),
        "preamble_hex": v.preamble.hex() if v.preamble is not None else None,
        "record_hex": record.hex(),
        "records_seen": len(v.records),
        "records_distinct": len(counts),
    }


def provenance(seed: int, count: int, vectors: list[Vector]) -> str:
    return f"""# Provenance of the FlightGear generic-protocol golden vectors

* FlightGear: Debian package `flightgear` {fg_package_version()} (`/usr/games/fgfs`, FG_ROOT
  `/usr/share/games/flightgear`), run headless:
  `dbus-run-session -- xvfb-run -a -s "-screen 0 320x240x24" fgfs --fdm=null --aircraft=ufo
  --enable-freeze --lat=37.5 --lon=-122.25 ... --data=DIR --generic=socket,out,10,127.0.0.1,PORT,udp,NAME ...`
  (the full option set: `testbed/fg/headless.py` and `tests/conformance/generic_run.py`).
* Made by `python tests/vectors/make_fg_generic.py --seed {seed} --count {count}`
  ({len(vectors)} protocols: {count} generated from the seed,
  {sum(v.name.startswith("quirk-") for v in vectors)} hand-made quirk files,
  {sum(v.source == "shipped" for v in vectors)} shipped Protocol/*.xml).
* Every datagram was captured on a UDP socket bound to 127.0.0.1. `record_hex` is the datagram
  FlightGear sent each tick (all ticks were identical unless `records_distinct` > 1), `preamble_hex`
  the first datagram when the file has a preamble.
* Generated files: `values` are what `prop_options` set (`--prop:TYPE:/path=value`). Shipped files:
  `values` are FlightGear's own property values, read in the same frame by a probe channel
  (binary doubles of the same nodes; strings through the telnet property server).
* Nothing here was edited by hand. Regenerate rather than edit.
"""


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seed", type=int, default=SEED)
    parser.add_argument("--count", type=int, default=COUNT)
    parser.add_argument("--fg-home", type=Path, default=None, help="reuse an FG_HOME (warm nav cache)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="fg-generic-") as tmp:
        work = Path(tmp)
        vectors = capture_generic(work, args.fg_home or work / "fg-home", args.seed, args.count)
    OUT.mkdir(parents=True, exist_ok=True)
    for old in list(OUT.glob("*.json")) + list(OUT.glob("*.xml")):
        old.unlink()
    for v in vectors:
        (OUT / f"{v.name}.xml").write_text(v.xml)
        (OUT / f"{v.name}.json").write_text(json.dumps(vector_json(v), indent=1) + "\n")
        if not v.records:
            print(f"warning: {v.name}: FlightGear sent nothing", file=sys.stderr)
    (OUT / "PROVENANCE.md").write_text(provenance(args.seed, args.count, vectors))
    print(f"wrote {len(vectors)} vectors to {OUT}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
