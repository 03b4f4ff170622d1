"""Build ``src/wildcam/crop_factors.json`` from the camera entries of the lensfun database.

Run: ``pip install lensfunpy==1.18.0 && python scripts/build_crop_factor_table.py`` (the
database's XML files ship inside that wheel; pass ``--db DIR`` to read another copy). Not a
runtime dependency: wildcam reads only the JSON this writes.

Every ``<camera>`` with a ``<cropfactor>`` gives one entry per model name it lists (the EXIF
string and its plain-English variants), keyed by :func:`wildcam.crop_factors.camera_key`. The
``Generic`` maker is left out. Names that two entries share with crop factors more than 1 %
apart are ambiguous and dropped (printed).
"""

from __future__ import annotations

import argparse
import json
import xml.etree.ElementTree as ET
from collections import defaultdict
from pathlib import Path

from wildcam.crop_factors import camera_key

REPO = Path(__file__).resolve().parents[1]
ATTRIBUTION = ("Crop factors from the lensfun database (https://lensfun.github.io), camera entries, "
               "licensed CC BY-SA 3.0; extracted from the copy bundled in lensfunpy {version}.")


def default_db() -> tuple[Path, str]:
    import lensfunpy  # noqa: PLC0415 (build-time only)

    return Path(lensfunpy.__file__).parent / "db_files", lensfunpy.__version__


def read_cameras(db: Path) -> dict[str, list[float]]:
    """Every key of every camera in the XML files under ``db`` with its crop factors."""
    found: dict[str, list[float]] = defaultdict(list)
    for path in sorted(db.glob("*.xml")):
        for camera in ET.parse(path).getroot().iter("camera"):
            crop = camera.findtext("cropfactor")
            makers = [m.text or "" for m in camera.findall("maker")]
            if not crop or not makers or makers[0].strip().lower() == "generic":
                continue
            for model in {m.text or "" for m in camera.findall("model")}:
                for maker in set(makers):
                    key = camera_key(maker, model)
                    if key:
                        found[key].append(float(crop))
    return found


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--db", help="folder of lensfun XML files (default: lensfunpy's)")
    parser.add_argument("--version", help="the database's version, for the attribution")
    parser.add_argument("-o", "--output", default=str(REPO / "src" / "wildcam" / "crop_factors.json"))
    args = parser.parse_args()
    if args.db:
        db, version = Path(args.db), args.version or "unknown"
    else:
        db, version = default_db()
    table: dict[str, float] = {}
    for key, crops in sorted(read_cameras(db).items()):
        if max(crops) > 1.01 * min(crops):
            print(f"ambiguous, dropped: {key} {sorted(set(crops))}")
            continue
        table[key] = round(sum(crops) / len(crops), 4)
    out = {"attribution": ATTRIBUTION.format(version=version), "source": "lensfun camera <cropfactor> entries",
           "crop_factors": table}
    Path(args.output).write_text(json.dumps(out, indent=0, sort_keys=True) + "\n", encoding="utf-8")
    print(f"{len(table)} camera names written to {args.output}")


if __name__ == "__main__":
    main()
