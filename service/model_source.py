"""Where the monitor, the replay and ``flutterwatch update`` find the pre-test model to update.

In this order:

1. ``--model MODEL.json`` (the monitor records it in the session MCAP as the ``model.json``
   attachment, so that a replay updates the same model);
2. the session's ``model.json`` attachment (replay, ``flutterwatch update``);
3. the model embedded in the loci file: ``flutterwatch predict`` (and the demo) write the model
   file's content as the loci file's ``model_document`` (:func:`model_extra`).

With none of them the model update is skipped with one note (``flutterwatch.service.steps.model_update``),
not an error. A model that is not the loci's (another name, fewer modes than the loci) is an
error: its flutter speed would not be the one the loci predict.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from flutterwatch.service.errors import ConfigError

MODEL_ATTACHMENT = "model.json"
LOCI_KEY = "model_document"


def model_extra(model_path: str | Path) -> dict[str, Any]:
    """The loci file's ``model_document`` entry: the model file's content (parsed JSON)."""
    from flutterwatch.predictor.errors import ModelError
    from flutterwatch.predictor.jsonfile import read_json

    doc = read_json(model_path, "model file", ModelError)
    try:  # the loci file is strict JSON: what it embeds must be too
        json.dumps(doc, allow_nan=False)
    except ValueError:
        raise ModelError(
            f"model file {model_path}: a non-finite number (NaN or Infinity) where "
            "the model loader does not read it (a name or a note?); the loci file "
            "embeds the model and must be strict JSON"
        ) from None
    return {LOCI_KEY: doc}


def parse_model_bytes(data: bytes, where: str) -> Any:
    """A model from a model file's bytes (an attachment)."""
    from flutterwatch.predictor.errors import ModelError
    from flutterwatch.predictor.model import parse_model

    return _parse(model_json(data, where), where, ModelError, parse_model)


def model_json(data: bytes, where: str) -> Any:
    """A model file's bytes (an attachment) as JSON data; ConfigError if they are not JSON."""
    try:
        return json.loads(data)
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise ConfigError(f"{where}: the model is not valid JSON ({exc})") from None


def _parse(raw: Any, where: str, error: type, parse: Any) -> Any:
    try:
        return parse(raw)
    except error:
        raise
    except (TypeError, KeyError, IndexError, AttributeError, ValueError, ArithmeticError) as exc:
        raise ConfigError(f"{where}: not a valid model ({type(exc).__name__}: {exc})") from None


def find_model(
    loci: Any,
    model_path: str | None = None,
    recorded: bytes | None = None,
    recorded_where: str = MODEL_ATTACHMENT,
) -> tuple[Any | None, dict[str, Any] | None]:
    """The model to update and its description for the report (``{"file", "source"}``), or
    ``(None, None)`` (see the module docstring).

    Raises
    ------
    ConfigError, ModelError
        An unreadable or invalid model, or one that is not the loci's.
    """
    from flutterwatch.predictor.errors import ModelError
    from flutterwatch.predictor.model import load_model, parse_model

    if model_path is not None:
        model, desc = load_model(model_path), {"file": model_path, "source": "--model"}
    elif recorded is not None:
        model, desc = (
            parse_model_bytes(recorded, recorded_where),
            {"file": recorded_where, "source": "recorded"},
        )
    elif loci is not None and isinstance(getattr(loci, "raw", None), dict) and LOCI_KEY in loci.raw:
        model = _parse(loci.raw[LOCI_KEY], f"the loci's {LOCI_KEY}", ModelError, parse_model)
        desc = {"file": "loci", "source": f"loci file {LOCI_KEY}"}
    else:
        return None, None
    if loci is not None:
        check_model_matches_loci(model, loci, desc["file"])
    desc["model"] = model.name
    return model, desc


def check_model_matches_loci(model: Any, loci: Any, where: str) -> None:
    """Refuse a model that is not the one the loci were predicted from."""
    from flutterwatch.predictor.structure import vibration_frequencies

    name = getattr(loci, "model", "")
    if name and model.name and name != model.name:
        raise ConfigError(
            f"model {where!r} is {model.name!r} but the loci were predicted from "
            f"{name!r}: give the loci's model"
        )
    n = len(vibration_frequencies(model))
    if n < len(loci.modes):
        raise ConfigError(
            f"model {where!r} has {n} modes, the loci {len(loci.modes)}: give the loci's model"
        )


def read_model_bytes(path: str | Path) -> bytes:
    """The model file's bytes (to record as the session's attachment)."""
    try:
        return Path(path).read_bytes()
    except OSError as exc:
        raise ConfigError(f"--model {str(path)!r}: cannot read ({exc.strerror})") from None


UPDATE_KEY = "model_update"
_STRUCTURE_ARRAYS = {
    "flexibility": ("flexibility", "mass", "damping", "rigid_body_modes"),
    "stiffness": ("stiffness", "mass", "damping"),
    "modal": ("frequencies_rad_s", "generalized_mass", "damping_ratio", "shapes"),
}


def updated_model_document(
    raw: dict[str, Any], updated: Any, record: dict[str, Any]
) -> dict[str, Any]:
    """The model file of the updated model: ``raw`` (the pre-test model file's content) with
    its ``structure`` replaced by the corrected one's (same kind, same format) and the update
    recorded under ``model_update`` (the corrections, their sigmas and covariance, the session
    and the flutter speeds); reading it back gives ``updated`` exactly (JSON floats round-trip).
    """
    s = updated.structure
    structure = {k: v for k, v in raw["structure"].items() if k in ("kind", "dof_order", "note")}
    for name in _STRUCTURE_ARRAYS[s.kind]:
        value = getattr(s, name)
        if value is not None:
            structure[name] = value.tolist()
    return {
        **{k: v for k, v in raw.items() if k != UPDATE_KEY},
        "structure": structure,
        UPDATE_KEY: record,
    }
