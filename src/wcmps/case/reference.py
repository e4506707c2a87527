"""Markdown reference of every case-file key, generated from the schema (docs/case-reference.md)."""

from __future__ import annotations

import types
import typing

from pydantic_core import PydanticUndefined

from . import schema

SECTIONS = [
    ("[case]", schema.CaseInfo), ("[domain]", schema.Domain), ("[particles]", schema.ParticlesCfg),
    ("[materials.water]", schema.Material), ("[materials.sediment]", schema.Sediment),
    ("[physics]", schema.Physics), ("[turbulence]", schema.Turbulence), ("[time]", schema.TimeCfg),
    ("[[fluid]] shape = \"box\" (default)", schema.FluidBox),
    ("[[fluid]] shape = \"polygon\"", schema.FluidPolygon),
    ("[[walls]] type = \"tank\"", schema.Tank), ("[[walls]] type = \"box\"", schema.WallBox),
    ("[[walls]] type = \"polyline\"", schema.Polyline),
    ("[[inflow]]", schema.Inflow), ("[[outflow]]", schema.Outflow),
    ("[walls.motion] (of any wall)", schema.WallMotion), ("[output]", schema.Output),
    ("output.pressure_probes = [{...}]", schema.PressureProbe),
    ("output.level_probes = [{...}]", schema.LevelProbe),
    ("output.bed_probes = [{...}]", schema.BedProbe), ("[numerics]", schema.Numerics),
]


def _type(ann) -> str:
    """Readable type names; ' or ' instead of '|' keeps markdown tables intact."""
    origin, args = typing.get_origin(ann), typing.get_args(ann)
    if origin is typing.Annotated:
        return _type(args[0])
    if origin is typing.Literal:
        return " or ".join(f'"{a}"' for a in args)
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_type(a) for a in args)
    if origin is list:
        return f"list[{_type(args[0])}]"
    if ann is type(None):
        return "none"
    return getattr(ann, "__name__", str(ann))


def markdown() -> str:
    out = ["# Case-file reference", "",
           "Generated from `src/wcmps/case/schema.py` (`python -m wcmps.case.reference`).",
           "Unknown keys are errors. `--set section.key=value` overrides any key from the command line;",
           "a number picks an entry of an array of tables (`--set walls.1.motion.acceleration=20`).",
           ""]
    for title, model in SECTIONS:
        out += [f"## {title}", "", (model.__doc__ or "").strip().splitlines()[0], "",
                "| key | type | default | meaning |", "|---|---|---|---|"]
        for name, f in model.model_fields.items():
            if name in ("case", "domain") and model is schema.Case:
                continue
            if f.default is not PydanticUndefined:
                default = repr(f.default)
            elif f.default_factory is not None:
                default = "(empty)" if f.default_factory in (list, dict) else "(see section)"
            else:
                default = "**required**"
            desc = (f.description or "").replace("|", "\\|")
            out.append(f"| `{name}` | {_type(f.annotation)} | {default} | {desc} |")
        out.append("")
    return "\n".join(out)


if __name__ == "__main__":
    print(markdown())
