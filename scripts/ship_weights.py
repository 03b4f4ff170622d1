"""Ship a trained run as the default model: copy its weights next to the package and write the
card (sha256, config, meta), adding settings measured afterwards on held-out cameras.

Usage: ``python scripts/ship_weights.py runs/NAME/model.pt [--measured bench.json]``, where
``bench.json`` is written by ``benchmarks/bench_calibration.py --json`` (its ``fusion`` entry:
solver threshold, auto-choice thresholds and fusion sigmas, fitted on all held-out sources).
``python scripts/ship_weights.py --card-only --measured bench.json`` updates only the shipped
card's measured settings (the weights file and its sha256 are untouched); with ``--card
runs/NAME/model.json`` it updates that run's card instead, so the applications' benchmarks can
be run on a candidate (``--weights runs/NAME/model.pt``) with its own fitted settings.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from wildcam.model.weights import DEFAULT_WEIGHTS, load_network, save_network


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("weights", type=Path, nargs="?")
    parser.add_argument("--measured", type=Path, help="bench_calibration.py --json output")
    parser.add_argument("--card-only", action="store_true", help="only update the shipped card's measured settings")
    parser.add_argument("--card", type=Path, help="with --card-only: the card to update (default: the shipped one)")
    args = parser.parse_args()
    if args.card_only:
        if not args.measured or args.weights:
            parser.error("--card-only takes --measured and no weights file")
        card_path = args.card or DEFAULT_WEIGHTS.with_suffix(".json")
        card = json.loads(card_path.read_text())
        _apply_measured(card["meta"], args.measured)
        card_path.write_text(json.dumps(card, indent=2) + "\n")
        print(f"updated {card_path} meta={json.dumps(card['meta'])}")
        return
    if args.card:
        parser.error("--card goes with --card-only")
    if args.weights is None:
        parser.error("a weights file is required")
    network, meta = load_network(args.weights)
    if args.measured:
        _apply_measured(meta, args.measured)
    DEFAULT_WEIGHTS.parent.mkdir(parents=True, exist_ok=True)
    save_network(network, DEFAULT_WEIGHTS, meta)
    print(f"shipped {DEFAULT_WEIGHTS} ({DEFAULT_WEIGHTS.stat().st_size / 2**20:.2f} MB) meta={json.dumps(meta)}")


def _apply_measured(meta: dict, measured: Path) -> None:
    fitted = json.loads(measured.read_text())["fusion"]
    meta["solver_threshold"] = fitted.pop("solver_threshold", meta.get("solver_threshold", 0.02))
    undone = fitted.pop("undone", None)
    meta["fusion"] = fitted
    if undone is not None:  # the evidence weights of enlarged photos' shrunk-back copies
        meta["fusion_undone"] = undone


if __name__ == "__main__":
    main()
