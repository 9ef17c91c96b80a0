"""Reading the project's text documents (YAML problem files, JSON results) with one-line errors."""
from __future__ import annotations

import json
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
