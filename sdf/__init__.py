"""The robots and scene objects of graphreach, as SDF files (data only; this module finds them)."""

from pathlib import Path

DIR = Path(__file__).resolve().parent


def path(name: str | Path) -> Path:
    """The path of an SDF file: a file name under sdf/, or any absolute path."""
    candidate = Path(name)
    if not candidate.is_absolute():
        candidate = DIR / candidate
    if not candidate.is_file():
        raise FileNotFoundError(f"SDF file not found: {candidate}")
    return candidate
