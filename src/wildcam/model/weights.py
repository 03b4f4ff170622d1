"""Saving and loading wildcam's trained networks.

A weights file is a ``torch.save`` of ``{"config": dict, "state_dict": fp16 tensors, "meta":
dict}``; beside it a JSON card records its ``sha256`` and the same ``meta``. Loading always
uses ``weights_only=True`` and ``strict=True``, and the shipped file is checked against the
recorded sha256 before it is unpickled.
"""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import tempfile
from pathlib import Path
from typing import Any

import torch

from .network import IncidenceNet

__all__ = ["DEFAULT_WEIGHTS", "WeightsError", "save_network", "load_network", "sha256_of"]

DEFAULT_WEIGHTS = Path(__file__).resolve().parent.parent / "weights" / "incidence_lite0.pt"


class WeightsError(RuntimeError):
    """The weights file is missing, corrupted or does not match its recorded checksum."""


def sha256_of(path: str | Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for chunk in iter(lambda: handle.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def _card_path(path: Path) -> Path:
    return path.with_suffix(".json")


def _read_card(card_path: Path) -> dict[str, Any]:
    """A weights card's JSON object; empty when the file is missing or is no JSON object."""
    try:
        card = json.loads(card_path.read_text())
    except (OSError, UnicodeDecodeError, ValueError):
        return {}
    return card if isinstance(card, dict) else {}


def save_network(network: IncidenceNet, path: str | Path, meta: dict[str, Any] | None = None) -> Path:
    """Write ``network`` in fp16 to ``path`` (atomically) and its JSON card with the sha256."""
    path = Path(path)
    state = {
        k: (v.detach().half() if v.is_floating_point() else v.detach()).cpu() for k, v in network.state_dict().items()
    }
    payload = {"config": dict(network.config), "state_dict": state, "meta": dict(meta or {})}
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
    os.close(fd)
    try:
        torch.save(payload, tmp)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    finally:
        Path(tmp).unlink(missing_ok=True)
    card = {"file": path.name, "sha256": sha256_of(path), "config": payload["config"], "meta": payload["meta"]}
    _card_path(path).write_text(json.dumps(card, indent=2) + "\n")
    return path


def load_network(
    path: str | Path | None = None, *, device: str | torch.device = "cpu", verify: bool = True
) -> tuple[IncidenceNet, dict[str, Any]]:
    """Build the network of a weights file and load it strictly.

    Args:
        path: weights file; None is the shipped model.
        device: where to put the network (float32, eval mode).
        verify: check the file's sha256 against its JSON card (always on for the shipped model).

    Returns:
        ``(network, meta)``: the file's meta, updated with the card's ``meta`` (settings
        measured after training, such as the fusion's confidence parameters).

    Raises:
        WeightsError: the file or card is missing, the checksum differs, or keys do not match.
    """
    shipped = path is None
    path = Path(DEFAULT_WEIGHTS if shipped else path)
    if not path.is_file():
        raise WeightsError(f"weights file not found: {path}")
    card_path = _card_path(path)
    card = _read_card(card_path)
    if verify or shipped:
        if not card_path.is_file():
            raise WeightsError(f"{path}: no checksum card {card_path.name} beside it")
        expected = card.get("sha256")
        if not isinstance(expected, str):
            raise WeightsError(f"{path}: {card_path.name} beside it records no sha256 (not a wildcam weights card)")
        actual = sha256_of(path)
        if actual != expected:
            raise WeightsError(f"{path}: sha256 {actual} does not match the recorded {expected}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except (RuntimeError, ValueError, EOFError, pickle.UnpicklingError):
        raise WeightsError(f"{path}: not a PyTorch file that loads safely (weights_only=True)") from None
    parts = (payload.get("config"), payload.get("state_dict")) if isinstance(payload, dict) else (None, None)
    if not all(isinstance(part, dict) for part in parts):
        raise WeightsError(f"{path}: not a wildcam weights file (no network config and state_dict)")
    try:
        network = IncidenceNet.from_config(payload["config"])
        state = {k: (v.float() if v.is_floating_point() else v) for k, v in payload["state_dict"].items()}
        network.load_state_dict(state, strict=True)
    except (RuntimeError, KeyError, AttributeError, TypeError, ValueError) as exc:
        raise WeightsError(f"{path}: cannot load the network ({exc})") from None
    network.to(device).eval()
    network.to(memory_format=torch.channels_last)
    meta = dict(payload["meta"]) if isinstance(payload.get("meta"), dict) else {}
    card_meta = card.get("meta", {})  # settings measured after training (e.g. fusion sigmas)
    if isinstance(card_meta, dict):
        meta.update(card_meta)
    return network, meta
