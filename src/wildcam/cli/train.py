"""``wildcam train --config CONFIG``: train (or resume) the incidence-field network."""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path
from typing import Any

from .common import EXIT_OK, fail

__all__ = ["add_parser"]


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "train",
        help="train the incidence-field network",
        description="Train or resume a run described by a JSON/YAML config (see wildcam.train.TrainConfig).",
    )
    p.add_argument("--config", type=Path, required=True, help="JSON or YAML file of TrainConfig fields")
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="override config fields")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    try:
        from ..model.weights import WeightsError
        from ..train import iterate_config_overrides, load_config, train
    except ImportError as exc:
        return fail(f"training needs extra packages ({exc}); install with: pip install 'wildcam[train]'")
    if not args.config.is_file():
        return fail(f"{args.config}: no such config file")
    try:
        config = load_config(args.config)
        overrides = dict(iterate_config_overrides(args.set))
        config = replace(config, **overrides)
    except (ValueError, TypeError) as exc:
        return fail(f"{args.config}: {exc}")
    try:
        checkpoint = train(config)  # checks the overridden fields' types first (train.checked_config)
    except (ValueError, WeightsError) as exc:  # a field of the wrong type, or what the run needs is missing
        return fail(f"{args.config}: {exc}")
    print(f"last checkpoint: {checkpoint}")
    return EXIT_OK
