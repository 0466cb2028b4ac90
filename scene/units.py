"""Length units of scene files: what a file declares, what a scenario says, and the scale to metres.

STL, OBJ, PLY, OFF and DXF carry no units: ``scene.units`` gives them (default metres). glTF is
metres by its specification; a STEP file names its own length unit, and trimesh's STEP reader
(cascadio, OpenCASCADE) converts it to metres. A ``scene.units`` that contradicts what the file
declares is refused rather than silently obeyed or ignored.
"""
from __future__ import annotations

import re
from pathlib import Path

from scene.errors import InputError

METRES_PER_UNIT = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254, "ft": 0.3048}

_SI_PREFIX = {"$": "m", ".CENTI.": "cm", ".MILLI.": "mm"}
_CONVERSION_NAMES = {"INCH": "in", "FOOT": "ft", "MILLIMETRE": "mm", "CENTIMETRE": "cm", "METRE": "m"}
_ENTITY = re.compile(r"#(\d+)\s*=\s*(.*?);\s*$", re.MULTILINE | re.DOTALL)
_UNIT_CONTEXT = re.compile(r"GLOBAL_UNIT_ASSIGNED_CONTEXT\s*\(\s*\(([^)]*)\)")
_SI_METRE = re.compile(r"SI_UNIT\s*\(\s*([^,\s]+)\s*,\s*\.METRE\.")
_CONVERSION = re.compile(r"CONVERSION_BASED_UNIT\s*\(\s*'([^']*)'")


def declared_units(path: Path) -> str | None:
    """The length unit a file declares (a key of METRES_PER_UNIT), ``"unknown"`` for a STEP unit
    Vantage cannot name, None for a format without units."""
    suffix = path.suffix.lower()
    if suffix in (".glb", ".gltf"):
        return "m"
    if suffix not in (".step", ".stp"):
        return None
    return _step_length_unit(path.read_text(encoding="latin-1", errors="replace"))


def _step_length_unit(text: str) -> str:
    """The length unit of a STEP file's representation context: the LENGTH_UNIT among the units its
    GLOBAL_UNIT_ASSIGNED_CONTEXT names (a conversion-based unit refers to SI metres in turn)."""
    entities = {int(number): body for number, body in _ENTITY.findall(text)}
    for body in entities.values():
        context = _UNIT_CONTEXT.search(body)
        if context is None:
            continue
        for reference in re.findall(r"#(\d+)", context.group(1)):
            unit = entities.get(int(reference), "")
            if "LENGTH_UNIT" not in unit:
                continue
            if (converted := _CONVERSION.search(unit)) is not None:
                return _CONVERSION_NAMES.get(converted.group(1).strip().upper(), "unknown")
            if (si := _SI_METRE.search(unit)) is not None:
                return _SI_PREFIX.get(si.group(1), "unknown")
    return "unknown"


def metres_per_file_unit(path: Path, units: str | None, given_in: tuple[str | Path, str]) -> float:
    """The factor from the file's coordinates to metres, as read (a self-describing file is read in
    metres already); InputError at ``given_in`` (file, field) when ``units`` contradicts the file."""
    declared = declared_units(path)
    if declared is None:
        return METRES_PER_UNIT[units or "m"]
    if units is not None and units != declared:
        says = "declares its own length unit" if declared == "unknown" else f"is in {declared}"
        raise InputError(*given_in, f"{units!r} contradicts {path.name}, which {says}; leave the units out for this file")
    return 1.0
