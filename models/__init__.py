"""Example models shipped with FlutterWatch (``flutterwatch.models``): read them with
:func:`flutterwatch.models.path`, which works from a checkout and from an installed wheel."""

from importlib import resources
from pathlib import Path

BAH_WING = "bah_wing.json"


def path(name: str = BAH_WING) -> Path:
    """The file ``name`` of the shipped models (default: the BAH wing of the seed paper)."""
    ref = resources.files(__name__) / name
    if not ref.is_file():
        available = sorted(
            p.name for p in resources.files(__name__).iterdir() if p.name.endswith(".json")
        )
        raise FileNotFoundError(f"no shipped model {name!r} (shipped: {', '.join(available)})")
    return Path(str(ref))
