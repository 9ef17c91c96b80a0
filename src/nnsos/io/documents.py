"""Reading the project's text documents (YAML problem files, JSON results) with one-line errors."""
from __future__ import annotations

import gzip
import hashlib
import json
import zlib
from pathlib import Path
from typing import Any

import yaml

from nnsos.errors import InputError


def load_document(path: str | Path, label: str) -> Any:
    """Parse ``path`` as YAML (``.yaml``/``.yml``) or JSON; ``label`` names the file in errors ("problem file")."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{label} {str(path)!r} not found")
    is_json = path.suffix.lower() == ".json"
    kind = "JSON" if is_json else "YAML"
    try:
        text = path.read_text(encoding="utf-8")
        return json.loads(text) if is_json else yaml.safe_load(text)
    except (yaml.YAMLError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{path.name}: not valid {kind} ({str(exc).splitlines()[0]})") from None
    except RecursionError:
        raise InputError(f"{path.name}: not valid {kind} (nested too deeply)") from None


def load_result(path: str | Path) -> Any:
    """A ``result.json``, with a certificate stored beside it (``{"file", "format", "sha256"}``, written for large
    certificates by :func:`nnsos.report.writer.write_json`) read back in place; its SHA-256 must match."""
    path = Path(path)
    data = load_document(path, "result file")
    ref = data.get("certificate") if isinstance(data, dict) else None
    if not (isinstance(ref, dict) and isinstance(ref.get("file"), str) and "sha256" in ref):
        return data
    name = ref["file"]
    if Path(name).name != name or ref.get("format") != "gzip-compressed JSON":
        raise InputError(f"{path.name}: certificate: expected a gzip-compressed JSON file beside it, got {ref!r:.120}")
    side = path.parent / name
    try:
        packed = side.read_bytes()
    except OSError as exc:
        raise InputError(f"{path.name}: certificate file {str(side)!r} cannot be read ({exc.strerror})") from None
    if hashlib.sha256(packed).hexdigest() != ref["sha256"]:
        raise InputError(f"{path.name}: certificate file {name!r} does not match its SHA-256 in result.json")
    try:
        data["certificate"] = json.loads(gzip.decompress(packed))
    except (OSError, EOFError, zlib.error, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{path.name}: certificate file {name!r} is not gzip-compressed JSON ({exc})") from None
    return data
