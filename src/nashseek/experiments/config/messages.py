"""The one-line errors of an experiment file: ``FILE: dotted.key: message``.

A pydantic error becomes a dotted key and a plain message (:func:`plain`); an error
found while building the runs is raised as :class:`Bad` on its dotted key; both are
turned into one :class:`~nashseek.errors.InputError` by :func:`fail`.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from typing import Any, get_args, get_origin

from pydantic import BaseModel
from pydantic_core import PydanticCustomError

from ...errors import InputError

__all__ = [
    "Bad",
    "bad_value",
    "custom",
    "fail",
    "is_mapping",
    "join",
    "options",
    "plain",
    "show",
    "submodel",
]


class Bad(Exception):
    """A semantic error on a dotted key (formatted as one line by :func:`fail`)."""

    def __init__(self, key: str, message: str):
        super().__init__(f"{key}: {message}")
        self.key, self.message = key, message


def bad_value(key: str, message: str) -> PydanticCustomError:
    """A validation error on ``key`` (relative to the table being validated)."""
    return PydanticCustomError("config", "{message}", {"message": message, "key": key})


def custom(message: str) -> PydanticCustomError:
    """A validation error on the value being validated."""
    return PydanticCustomError("config", "{message}", {"message": message})


def options(names: Iterable[Any]) -> str:
    return ", ".join(repr(n) for n in names)


def show(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, dict):
        return "a table"
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def join(loc: Iterable[Any]) -> str:
    """The dotted key of a location: ``run.noise.sigma_x``, ``graph.edges[1]``."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            part = str(part)
            shown = part if part.isidentifier() else json.dumps(part)
            out += f".{shown}" if out else shown
    return out or "(the file)"


def submodel(annotation: Any) -> type[BaseModel] | None:
    """The table model a field holds (through ``X | None``), if it holds one."""
    for arg in (annotation, *get_args(annotation)):
        if isinstance(arg, type) and issubclass(arg, BaseModel):
            return arg
    return None


def is_mapping(annotation: Any) -> bool:
    """Whether a field holds a free table (``dict[str, ...]``, through ``X | None``)."""
    return any(get_origin(a) is dict for a in (annotation, *get_args(annotation)))


def _model_at(root: type[BaseModel], loc: list[Any]) -> type[BaseModel] | None:
    model: type[BaseModel] | None = root
    for part in loc:
        if model is None or not isinstance(part, str) or part not in model.model_fields:
            return None
        model = submodel(model.model_fields[part].annotation)
    return model


_EXPECTED = {
    "float_type": "a number",
    "float_parsing": "a number",
    "int_type": "an integer",
    "int_parsing": "an integer",
    "int_from_float": "an integer",
    "string_type": "a string",
    "bool_type": "true or false",
    "list_type": "a list",
    "tuple_type": "a list",
    "dict_type": "a table",
    "model_type": "a table",
    "model_attributes_type": "a table",
    "finite_number": "a finite number",
}

_BOUNDS = {
    "greater_than": ">",
    "greater_than_equal": ">=",
    "less_than": "<",
    "less_than_equal": "<=",
}


def plain(error: Mapping[str, Any], root: type[BaseModel]) -> tuple[str, str]:
    """``(dotted key, plain message)`` of one pydantic error of the model ``root``."""
    loc = list(error["loc"])
    ctx = error.get("ctx") or {}
    if "key" in ctx:  # a custom error on a key below the table that raised it
        loc += [int(p) if p.isdigit() else p for p in ctx["key"].split(".")]
    kind, value = error["type"], error.get("input")
    key = join(loc)
    if kind == "config":
        return key, ctx["message"]
    if kind == "missing":
        model = _model_at(root, loc[:-1])
        held = model.model_fields.get(str(loc[-1])) if model is not None else None
        what = "table" if held is not None and submodel(held.annotation) else "key"
        return key, f"required {what} is missing"
    if kind == "extra_forbidden":
        model = _model_at(root, loc[:-1])
        if model is None:
            return key, "unknown key"
        where = join(loc[:-1]) if loc[:-1] else "the file"
        return key, f"unknown key ({where} takes {', '.join(model.model_fields)})"
    if kind in _EXPECTED:
        return key, f"expected {_EXPECTED[kind]}, got {show(value)}"
    if kind == "literal_error":
        return key, f"expected one of {ctx['expected']}, got {show(value)}"
    if kind in _BOUNDS:
        limit = next(iter(ctx.values()))
        noun = "an integer" if isinstance(limit, int) else "a number"
        return key, f"expected {noun} {_BOUNDS[kind]} {limit:g}, got {show(value)}"
    if kind in ("too_short", "too_long"):
        lo, hi = ctx.get("min_length"), ctx.get("max_length")
        want = f"exactly {lo}" if lo == hi and lo is not None else None
        if want is None:
            want = f"at least {lo}" if kind == "too_short" else f"at most {hi}"
        return key, f"expected {want} item(s), got {show(value)}"
    return key, str(error.get("msg", "invalid value"))


def fail(source: str, key: str, message: str, context: str = "") -> InputError:
    """The one-line error: ``SOURCE: KEY CONTEXT: MESSAGE``."""
    return InputError(f"{source}: {key}{context}: {message}")
