"""params.py — node parameter models: named, typed, bounded, with units and defaults.

A node's parameters are a pydantic model derived from ``Params`` (unknown names are
rejected, values are never coerced across types: ``"3"`` is not an int). Values are
validated as JSON in strict mode, so a JSON array fills a tuple and ``2`` fills a float. Declare
fields with ``param(default, unit="mm", ge=0, description=...)``.
"""

from __future__ import annotations

import json
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from bonegraph.errors import ParamError


class Params(BaseModel):
    """Base of every node parameter model (frozen, strict, no extra fields)."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)


def param(
    default: Any,
    description: str,
    *,
    unit: str | None = None,
    ge: float | None = None,
    le: float | None = None,
    gt: float | None = None,
    lt: float | None = None,
    choices: tuple | None = None,
    **kwargs: Any,
) -> Any:
    """A documented parameter field; ``unit`` ("mm", "HU", "mm3", "deg") shows in docs."""
    extra: dict[str, Any] = {}
    if unit:
        extra["unit"] = unit
    if choices:
        extra["choices"] = list(choices)
    return Field(
        default,
        description=description,
        ge=ge,
        le=le,
        gt=gt,
        lt=lt,
        json_schema_extra=extra or None,
        **kwargs,
    )


class NoParams(Params):
    """For nodes without parameters."""


def validate_params(model: type[Params], values: dict, where: str) -> Params:
    """Build ``model`` from ``values`` or raise ``ParamError`` listing every problem."""
    try:
        return model.model_validate_json(json.dumps(values, allow_nan=False))
    except ValueError as exc:
        if not isinstance(exc, ValidationError):
            raise ParamError(f"{where}: NaN or infinity is not a valid parameter value") from None
        raise _param_error(model, exc, where) from None


def _param_error(model: type[Params], exc: ValidationError, where: str) -> ParamError:
    problems = []
    for error in exc.errors():
        loc = ".".join(str(p) for p in error["loc"]) or "?"
        if error["type"] == "extra_forbidden":
            known = ", ".join(model.model_fields) or "none"
            problems.append(f"{where}.{loc}: unknown parameter (known: {known})")
        else:
            problems.append(f"{where}.{loc}: {error['msg']} (got {error.get('input')!r})")
    return ParamError("; ".join(problems))


def params_doc(model: type[Params]) -> list[dict]:
    """One dict per parameter: name, type, default, unit, bounds, description."""
    schema = model.model_json_schema()
    props = schema.get("properties", {})
    rows = []
    for name, field in model.model_fields.items():
        prop = props.get(name, {})
        bounds = {
            k: prop[k] for k in ("minimum", "maximum", "exclusiveMinimum", "exclusiveMaximum") if k in prop
        }
        rows.append(
            {
                "name": name,
                "type": prop.get("type") or _any_of_types(prop),
                "default": field.default,
                "unit": prop.get("unit"),
                "choices": prop.get("choices"),
                "bounds": bounds,
                "description": field.description or "",
            }
        )
    return rows


def _any_of_types(prop: dict) -> str:
    types = [p.get("type", "?") for p in prop.get("anyOf", [])]
    return "|".join(types) if types else "any"
