"""Row fingerprints: a digest of everything that determines a sweep row besides its key.

A row's key (model, method, suite, task, perturbation, armed step, episode index) says *which*
episode it is; its fingerprint says *under what*: the resolved protocol (after ``include:`` and CLI
overrides, minus settings that cannot change a row such as the output folder or the batch size),
the method's resolved policy config, the checkpoint's identity (content hashes of its files, or
its Hub revision), the env's render options and the lerobot / lerobot_care versions.

The sweep keeps the components behind every digest in ``<output_dir>/fingerprints.json``, so a
mismatch can be explained field by field (``diff_components``).
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from pathlib import Path
from typing import Any

FINGERPRINTS_NAME = "fingerprints.json"
# Protocol fields that cannot change a row: where rows go, how many envs share a batch (rows are
# keyed by episode, tested batch-size independent for deterministic policies), smoke-run task limits,
# lazy rendering and forking (both tested to give identical rows), and where the work runs.
NOT_IN_FINGERPRINT = (
    "output_dir", "batch_size", "max_tasks", "policy_path", "methods", "lazy_render", "fork", "executor", "workers",
    "ray",
)
_HASHED_SUFFIXES = (".json", ".safetensors", ".bin", ".pt", ".model", ".txt")


def _later_defaults() -> dict[tuple[str, ...], Any]:
    """Fields added after rows were first committed, with the default that reproduces the old rows.
    They enter a fingerprint only when set away from that default, so those rows still resume."""
    import dataclasses

    from lerobot_care.care.config import AacConfig, CorrectorConfig

    return {
        ("protocol", "duration_unit"): "env_steps",
        ("policy", "care", "strategy"): "care",
        ("policy", "care", "length"): 15,
        ("policy", "care", "aac"): dataclasses.asdict(AacConfig()),
        ("policy", "care", "corrector"): dataclasses.asdict(CorrectorConfig()),
    }


def drop_later_defaults(protocol: dict, policy_config: dict) -> None:
    """Remove, in place, the later-added fields that hold their default (see ``_later_defaults``)."""
    roots = {"protocol": protocol, "policy": policy_config}
    for path, default in _later_defaults().items():
        node = roots[path[0]]
        for key in path[1:-1]:
            node = node.get(key) if isinstance(node, dict) else None
        if isinstance(node, dict) and path[-1] in node and node[path[-1]] == default:
            del node[path[-1]]


def digest(components: dict[str, Any]) -> str:
    blob = json.dumps(components, sort_keys=True, default=str, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def checkpoint_identity(path_or_id: str | os.PathLike) -> dict[str, Any]:
    """Content hashes of a local checkpoint's files (config, weights, processors, sidecars), or the
    Hub repo id and the commit its cached snapshot resolves to."""
    path = Path(str(path_or_id))
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.is_file() and p.suffix in _HASHED_SUFFIXES)
        if not files:
            raise ValueError(f"policy_path {str(path)!r} holds no config or weights files")
        return {"kind": "local", "files": {p.name: _sha256(p) for p in files}}
    from huggingface_hub import snapshot_download

    try:
        local = Path(snapshot_download(repo_id=str(path_or_id), allow_patterns=["config.json"]))
    except Exception as exc:  # offline and not cached, or no such repo
        raise ValueError(
            f"policy_path {str(path_or_id)!r} is neither a local checkpoint directory nor a resolvable Hub repo "
            f"({type(exc).__name__}: {exc})"
        ) from exc
    return {"kind": "hub", "repo_id": str(path_or_id), "revision": local.name}


def versions() -> dict[str, str]:
    import lerobot

    import lerobot_care

    return {"lerobot": lerobot.__version__, "lerobot_care": lerobot_care.__version__}


def _flatten(d: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(d, dict):
        out: dict[str, Any] = {}
        for k, v in d.items():
            out.update(_flatten(v, f"{prefix}.{k}" if prefix else str(k)))
        return out
    return {prefix: d}


def diff_components(old: dict[str, Any], new: dict[str, Any], limit: int = 8) -> list[str]:
    """Human-readable ``field: old -> new`` lines for the dotted fields that differ."""
    a, b = _flatten(old), _flatten(new)
    lines = []
    for key in sorted(set(a) | set(b)):
        if a.get(key, "<absent>") != b.get(key, "<absent>"):
            lines.append(f"{key}: {a.get(key, '<absent>')!r} -> {b.get(key, '<absent>')!r}")
    if len(lines) > limit:
        lines = lines[:limit] + [f"... and {len(lines) - limit} more"]
    return lines


def load_fingerprints(output_dir: str | Path) -> dict[str, dict]:
    path = Path(output_dir) / FINGERPRINTS_NAME
    if not path.exists():
        return {}
    return json.loads(path.read_text())


def save_fingerprint(output_dir: str | Path, fp: str, components: dict[str, Any]) -> None:
    """Add one digest's components to fingerprints.json (atomic replace; existing entries kept)."""
    out = Path(output_dir)
    out.mkdir(parents=True, exist_ok=True)
    known = load_fingerprints(out)
    if known.get(fp) == json.loads(json.dumps(components, default=str)):
        return
    known[fp] = components
    fd, tmp = tempfile.mkstemp(dir=out, suffix=".tmp")
    with os.fdopen(fd, "w") as f:
        json.dump(known, f, indent=1, sort_keys=True, default=str)
    os.replace(tmp, out / FINGERPRINTS_NAME)


class FingerprintMismatchError(ValueError):
    pass


def check_rows_match(rows, method: str, model: str, fp: str, components: dict, output_dir) -> None:
    """Stop if the rows file holds rows of this (model, method) under another fingerprint."""
    others = sorted({r.fingerprint for r in rows if r.method == method and r.model == model and r.fingerprint != fp})
    if not others:
        return
    known = load_fingerprints(output_dir)
    lines = []
    for other in others:
        if other in known:
            lines += [f"  {line}" for line in diff_components(known[other], components)]
        else:
            lines.append(f"  (no components recorded for {other or 'an empty fingerprint'})")
    rows_path = Path(output_dir) / "rows.jsonl"
    raise FingerprintMismatchError(
        f"{rows_path} already holds rows of model={model!r} method={method!r} with fingerprint "
        f"{', '.join(repr(o) for o in others)}, but this run's is {fp!r}. Differing fields (old -> new):\n"
        + "\n".join(lines)
        + "\nNothing was resumed or deleted: use another --output_dir, or restore the old settings."
    )
