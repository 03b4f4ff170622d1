"""Ship a trained run as the default model: copy its weights next to the package and write the
card (sha256, config, meta), adding settings measured afterwards on held-out cameras.

Usage: ``python scripts/ship_weights.py runs/NAME/model.pt [--measured bench.json]``, where
``bench.json`` is written by ``benchmarks/bench_calibration.py --json`` (its ``fusion`` entry:
solver threshold, auto-choice thresholds and fusion sigmas, fitted on all held-out sources).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from wildcam.model.weights import DEFAULT_WEIGHTS, load_network, save_network


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("weights", type=Path)
    parser.add_argument("--measured", type=Path, help="bench_calibration.py --json output")
    args = parser.parse_args()
    network, meta = load_network(args.weights)
    if args.measured:
        fitted = json.loads(args.measured.read_text())["fusion"]
        meta["solver_threshold"] = fitted.pop("solver_threshold", meta.get("solver_threshold", 0.02))
        meta["fusion"] = fitted
    DEFAULT_WEIGHTS.parent.mkdir(parents=True, exist_ok=True)
    save_network(network, DEFAULT_WEIGHTS, meta)
    print(f"shipped {DEFAULT_WEIGHTS} ({DEFAULT_WEIGHTS.stat().st_size / 2**20:.2f} MB) meta={json.dumps(meta)}")


if __name__ == "__main__":
    main()
