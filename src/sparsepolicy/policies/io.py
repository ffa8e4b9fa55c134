"""Saving and loading actors and regressors as JSON config plus tensors, without pickle.

One ``.safetensors`` file per object. Its metadata holds the format tag, the kind of object, the
JSON config that rebuilds it (``make_actor(name, **config)``) and a SHA-256 over config and
tensors; loading rebuilds the object from the config and loads the tensors, so no code from the
file is executed. The checksum detects corruption and accidental edits (it is not a signature).
Files are written atomically: a temporary file in the same directory, fsync, ``os.replace``.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import safetensors.torch
import torch
from safetensors import SafetensorError, safe_open
from torch import nn

from sparsepolicy._atomic import atomic_write_bytes
from sparsepolicy.policies.actors import ACTORS, make_actor
from sparsepolicy.policies.regression import SparsePolynomialRegressor

__all__ = ["FORMAT", "load_actor", "load_regressor", "save_actor", "save_regressor"]

FORMAT = "sparsepolicy/1"


def _digest(kind: str, config: str, tensors: Mapping[str, torch.Tensor]) -> str:
    h = hashlib.sha256()
    h.update(f"{FORMAT}\0{kind}\0{config}".encode())
    for name in sorted(tensors):
        t = tensors[name]
        h.update(f"\0{name}\0{t.dtype}\0{tuple(t.shape)}\0".encode())
        h.update(t.numpy().tobytes())
    return h.hexdigest()


def _save(path: str | os.PathLike, kind: str, config: Mapping[str, Any], state: Mapping) -> Path:
    path = Path(path)
    tensors = {name: t.detach().cpu().contiguous() for name, t in state.items()}
    config_json = json.dumps(config, sort_keys=True)
    metadata = {
        "format": FORMAT,
        "kind": kind,
        "config": config_json,
        "sha256": _digest(kind, config_json, tensors),
    }
    atomic_write_bytes(path, _canonical(safetensors.torch.save(tensors, metadata=metadata)))
    return path


def _canonical(data: bytes) -> bytes:
    """``data``, a safetensors file, with its JSON header's keys sorted: the library writes
    the metadata from a hash map, in an order that changes from process to process, so the
    same actor would not give the same bytes (a resumed run's files must equal an
    uninterrupted run's). The tensor offsets stay valid: they count from the header's end.

    The header is padded with spaces to a multiple of 8 bytes, as safetensors writes it (the
    tensors then start aligned).
    """
    size = int.from_bytes(data[:8], "little")
    header = json.loads(data[8 : 8 + size])
    text = json.dumps(header, sort_keys=True, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 8)
    return len(text).to_bytes(8, "little") + text + data[8 + size :]


def _load(path: str | os.PathLike, kind: str) -> tuple[dict[str, Any], dict[str, torch.Tensor]]:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: not an existing file")
    try:
        with safe_open(path, framework="pt") as f:
            metadata = f.metadata() or {}
            tensors = {name: f.get_tensor(name) for name in f.keys()}
    except SafetensorError as err:
        raise ValueError(
            f"{path}: not a readable safetensors file, truncated or corrupt ({err})"
        ) from err
    if metadata.get("format") != FORMAT:
        raise ValueError(
            f"{path}: not a {FORMAT} file (metadata format {metadata.get('format')!r})"
        )
    if metadata.get("kind") != kind:
        raise ValueError(f"{path}: holds a saved {metadata.get('kind')!r}, expected {kind!r}")
    config_json = metadata.get("config", "")
    if metadata.get("sha256") != _digest(kind, config_json, tensors):
        raise ValueError(f"{path}: checksum mismatch, the file was modified or corrupted")
    try:
        return json.loads(config_json), tensors
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}: the config is not valid JSON ({err})") from err


def _load_state(module: nn.Module, tensors: dict[str, torch.Tensor], path: Path) -> None:
    dtypes = {t.dtype for t in tensors.values() if t.is_floating_point()}
    if len(dtypes) == 1:  # keep float64 models in float64
        module.to(dtypes.pop())
    try:
        module.load_state_dict(tensors, strict=True)
    except RuntimeError as err:
        raise ValueError(f"{path}: the tensors do not match the config ({err})") from err


def save_actor(actor: nn.Module, path: str | os.PathLike) -> Path:
    """Write an actor from ``ACTORS`` to one ``.safetensors`` file.

    Args:
        actor: A registered actor (``type(actor).kind`` in ``ACTORS``).
        path: Destination file; replaced atomically if it exists.

    Returns:
        The path written.
    """
    kind = getattr(type(actor), "kind", None)
    if ACTORS.get(kind) is not type(actor):
        raise ValueError(f"actor must be an instance of one of {sorted(ACTORS)}, got {actor!r}")
    return _save(path, "actor", {"name": kind, "config": actor.config()}, actor.state_dict())


def load_actor(path: str | os.PathLike) -> nn.Module:
    """Rebuild an actor written by ``save_actor``, on the CPU and in eval mode.

    Raises:
        FileNotFoundError: If ``path`` is not a file.
        ValueError: Naming the file, if it is truncated, corrupt, modified, or not an actor.
    """
    header, tensors = _load(path, "actor")
    try:
        actor = make_actor(header["name"], **header["config"])
    except (KeyError, TypeError, ValueError) as err:
        raise ValueError(f"{path}: cannot rebuild the actor from its config ({err})") from err
    _load_state(actor, tensors, Path(path))
    return actor.eval()


def save_regressor(regressor: SparsePolynomialRegressor, path: str | os.PathLike) -> Path:
    """Write a fitted ``SparsePolynomialRegressor`` to one ``.safetensors`` file."""
    regressor._check_fitted()
    model = regressor.model_
    config = {
        "params": regressor.get_params(),
        "n_inputs": model.library.n_inputs,
        "n_outputs": model.n_outputs,
        "y_1d": regressor.y_1d_,
    }
    return _save(path, "regressor", config, model.state_dict())


def load_regressor(path: str | os.PathLike) -> SparsePolynomialRegressor:
    """Rebuild a regressor written by ``save_regressor`` (fitted, ready to ``predict``).

    Raises:
        FileNotFoundError: If ``path`` is not a file.
        ValueError: Naming the file, if it is truncated, corrupt, modified, or not a regressor.
    """
    header, tensors = _load(path, "regressor")
    try:
        regressor = SparsePolynomialRegressor(**header["params"])
        model = regressor._new_model(header["n_inputs"], header["n_outputs"])
    except (KeyError, TypeError, ValueError) as err:
        raise ValueError(f"{path}: cannot rebuild the regressor from its config ({err})") from err
    _load_state(model, tensors, Path(path))
    return regressor._set_model(model, bool(header["y_1d"]))
