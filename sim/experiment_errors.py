"""One line per bad experiment: the key path and what is allowed there.

pydantic reports where validation failed (`loc`, with the tag of a tagged union as an extra
element) and a generic message ("Input should be greater than 0"). This module walks the schema
along `loc` to print the path as the file spells it (controllers[1].options.discretisation) and
to say what the key allows (its type, bounds, literal choices, or the keys of its table).
"""

from __future__ import annotations

import types
from typing import Annotated, Literal, Union, get_args, get_origin

import annotated_types
from pydantic import BaseModel, ValidationError
from pydantic.fields import FieldInfo

from kappa.codegen.errors import ScenarioError


class ExperimentError(ScenarioError):
    """An experiment that cannot run as written: the message names the key path."""


def _strip(tp) -> tuple[object, list]:
    """(type, constraint metadata) with Annotated layers and Optional's None removed."""
    metadata: list = []
    while True:
        origin = get_origin(tp)
        if origin is Annotated:
            tp, *extra = get_args(tp)
            for item in extra:
                metadata.extend(item.metadata if isinstance(item, FieldInfo) else [item])
            continue
        if origin in (Union, types.UnionType):
            args = [a for a in get_args(tp) if a is not type(None)]
            if len(args) == 1:
                tp = args[0]
                continue
        return tp, metadata


def _is_model(tp) -> bool:
    return isinstance(tp, type) and issubclass(tp, BaseModel)


def _union_members(tp) -> list:
    if get_origin(tp) in (Union, types.UnionType):
        return [a for a in get_args(tp) if a is not type(None)]
    return []


def _tag_of(model) -> str | None:
    field = model.model_fields.get("kind")
    if field is None:
        return None
    args = get_args(field.annotation)
    return args[0] if get_origin(field.annotation) is Literal and len(args) == 1 else None


def _tagged(tp) -> dict[str, type] | None:
    """{tag: model} if tp is a union of models tagged by `kind`."""
    members = _union_members(_strip(tp)[0])
    if members and all(_is_model(m) and _tag_of(m) for m in members):
        return {_tag_of(m): m for m in members}
    return None


def _bounds(metadata: list) -> str:
    words = {annotated_types.Gt: ("> ", "gt"), annotated_types.Ge: (">= ", "ge"),
             annotated_types.Lt: ("< ", "lt"), annotated_types.Le: ("<= ", "le")}
    parts = []
    for item in metadata:
        for cls, (word, attr) in words.items():
            if isinstance(item, cls):
                parts.append(f"{word}{getattr(item, attr):g}")
    lengths = {type(item): item for item in metadata if isinstance(item, (annotated_types.MinLen, annotated_types.MaxLen))}
    low, high = lengths.get(annotated_types.MinLen), lengths.get(annotated_types.MaxLen)
    if low and high and low.min_length == high.max_length:
        parts.append(f"exactly {low.min_length} long")
    else:
        if low and low.min_length:
            parts.append(f"at least {low.min_length} long")
        if high:
            parts.append(f"at most {high.max_length} long")
    return " and ".join(parts)


def allowed(tp, metadata: list | None = None) -> str:
    """What a key of type `tp` (with constraints) accepts, in words."""
    tp, extra = _strip(tp)
    metadata = list(metadata or []) + extra
    bounds = _bounds(metadata)
    tags = _tagged(tp)
    if tags:
        return f"a table with kind = {' | '.join(repr(t) for t in tags)}"
    members = _union_members(tp)
    if members:
        return " or ".join(allowed(m) for m in members)
    origin = get_origin(tp)
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in get_args(tp))
    if origin is list:
        (item,) = get_args(tp)
        return "a list" + (f" ({bounds})" if bounds else "") + f", each {allowed(item)}"
    if origin is dict:
        return f"a table of name = {allowed(get_args(tp)[1])}"
    if _is_model(tp):
        return "a table with keys " + ", ".join(tp.model_fields)
    name = {float: "a number", int: "a whole number", bool: "true or false", str: "a string"}.get(tp, str(tp))
    return f"{name} {bounds}".strip()


def _walk(root: type, loc: tuple) -> tuple[str, object, list, type | None]:
    """(path text, type at the end, its constraints, the model whose key it is) along `loc`."""
    path = ""
    tp: object = root
    metadata: list = []
    parent: type | None = None
    i = 0
    while i < len(loc):
        element = loc[i]
        bare, _ = _strip(tp)
        tags = _tagged(bare)
        if tags is not None and isinstance(element, str) and element in tags:
            tp, metadata, i = tags[element], [], i + 1  # the tag pydantic puts in loc: not a key
            continue
        if tags is None and _union_members(bare):
            return path, tp, metadata, parent  # pydantic names the member it tried: not a key
        if _is_model(bare):
            parent = bare
            path += f".{element}" if path else str(element)
            field = bare.model_fields.get(element)
            if field is None:
                return path, None, [], parent
            tp, metadata = field.annotation, list(field.metadata)
        elif get_origin(bare) is list:
            path += f"[{element}]"
            tp, metadata, parent = get_args(bare)[0], [], None
        elif get_origin(bare) is dict:
            path += f".{element}"
            tp, metadata, parent = get_args(bare)[1], [], None
        else:
            path += f".{element}"
            tp, metadata = None, []
        i += 1
    return path, tp, metadata, parent


def _shown(value: object) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def format_error(error: dict, root: type) -> str:
    """One line for one pydantic error dict."""
    path, tp, metadata, parent = _walk(root, tuple(error["loc"]))
    path = path or "(the file)"
    kind = error["type"]
    ctx = error.get("ctx") or {}
    if kind == "extra_forbidden":
        keys = ", ".join(parent.model_fields) if parent else "none"
        return f"{path}: unknown key; allowed: {keys}"
    if kind == "union_tag_invalid":
        return f"{path}.kind: unknown kind {ctx.get('tag')!r}; allowed: {ctx.get('expected_tags')}"
    if kind == "union_tag_not_found":
        tags = _tagged(tp) if tp is not None else None
        return f"{path}.kind: missing; allowed: {', '.join(repr(t) for t in tags or ())}"
    if kind == "missing":
        return f"{path}: missing; allowed: {allowed(tp, metadata)}" if tp is not None else f"{path}: missing"
    what = allowed(tp, metadata) if tp is not None else error["msg"]
    return f"{path}: {_shown(error.get('input'))} is not allowed; allowed: {what}"


def from_validation(exc: ValidationError, root: type, where: str = "") -> ExperimentError:
    """An ExperimentError with the first problem on one line (and how many more there are)."""
    errors = exc.errors()
    paths = {_walk(root, tuple(e["loc"]))[0] for e in errors}  # a union's members fail at one path
    line = format_error(errors[0], root)
    if len(paths) > 1:
        line += f" (and {len(paths) - 1} more problem{'s' if len(paths) > 2 else ''})"
    return ExperimentError(f"{where}{line}")


__all__ = ["ExperimentError", "allowed", "format_error", "from_validation"]
