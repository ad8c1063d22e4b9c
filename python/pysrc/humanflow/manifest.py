"""What the engine reads from an engine file, from the engine's own code: the checks of a config,
and the tensor manifest (every tensor's name and shape) of a config it accepts.

    from humanflow import manifest
    manifest.config_problems(cfg)      # [] where the engine accepts cfg (a dict)
    manifest.tensor_manifest(cfg)      # {"roots": [...], "tensors": [{"name", "shape", ...}]}

An exporter (tools/export.py) uses these instead of checks and tensor lists of its own, so it
never writes a file the engine refuses.
"""

from __future__ import annotations

import json
from typing import Any, Dict, List

from . import _humanflow as _native

ROOTS = tuple(_native.tensor_roots())
"""The first part of every tensor name an engine file may hold (`encoder`, `policy_norm`, ...)."""


def _config_json(config: Dict[str, Any]) -> str:
    if not isinstance(config, dict):
        raise TypeError(f"config: expected a dict, got {type(config).__name__}")
    try:
        return json.dumps(config, allow_nan=False)
    except (TypeError, ValueError) as e:
        raise ValueError(f"config: not JSON: {e}") from None


def config_problems(config: Dict[str, Any]) -> List[str]:
    """Every problem the engine finds in `config`, in its words; empty where it accepts it."""
    return list(_native.config_problems(_config_json(config)))


def tensor_manifest(config: Dict[str, Any]) -> Dict[str, Any]:
    """The tensors of `config`'s engine file: `{"roots": [...], "tensors": [{"name": str,
    "shape": [int], "keep_f32": bool, "latent_input": bool}, ...]}` in the file's order.
    A config the engine refuses is a ValueError listing its problems."""
    return json.loads(_native.tensor_manifest(_config_json(config)))
