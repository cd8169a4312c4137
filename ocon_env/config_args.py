"""Config dataclasses to command lines: every option a typed field whose docstring becomes its ``--help`` line.

Beside ``config_io`` (configs to and from JSON), and like it standard library only: ``ocon``'s command
modules and the library's own ``python -m`` entry points build their parsers from it.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import textwrap
import typing


def field_docs(cls) -> dict[str, str]:
    """Attribute docstrings (the string literal right after each field) of a dataclass."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        try:
            tree = ast.parse(textwrap.dedent(inspect.getsource(klass)))
        except (OSError, TypeError):
            continue
        body = tree.body[0].body
        for node, nxt in zip(body, body[1:] + [None], strict=True):
            if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
                if isinstance(nxt, ast.Expr) and isinstance(getattr(nxt, "value", None), ast.Constant):
                    docs[node.target.id] = " ".join(str(nxt.value.value).split())
    return docs


def _scalar(kind):
    return kind if kind in (int, float, str) else str


def _converter(hint):
    """A string -> value converter for a field's type (tuples: comma/space separated; 'none' -> None)."""
    args = [a for a in typing.get_args(hint) if a is not type(None)]
    optional = type(None) in typing.get_args(hint)
    inner = args[0] if optional and args else hint
    if typing.get_origin(inner) is tuple:
        kind = _scalar(typing.get_args(inner)[0])

        def convert(text: str):
            if optional and text.lower() == "none":
                return None
            return tuple(kind(p) for p in text.replace(",", " ").split())

        return convert
    kind = _scalar(inner)
    if optional:
        return lambda text: None if text.lower() == "none" else kind(text)
    return kind


def add_dataclass(parser: argparse.ArgumentParser, cls, skip: tuple[str, ...] = ()) -> None:
    """Add one ``--kebab-name`` option per field of ``cls`` (bools become --x / --no-x)."""
    docs = field_docs(cls)
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if f.name in skip:
            continue
        flag = "--" + f.name.replace("_", "-")
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()  # type: ignore[misc]
        help_text = f"{docs.get(f.name, '')} (default: {default})"
        if hints[f.name] is bool:
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=default, help=help_text)
        else:
            parser.add_argument(flag, type=_converter(hints[f.name]), default=default, help=help_text)


def build(cls, ns: argparse.Namespace, **extra):
    """Instantiate ``cls`` from the parsed namespace (fields only)."""
    names = {f.name for f in dataclasses.fields(cls)}
    values = {k: v for k, v in vars(ns).items() if k in names}
    values.update(extra)
    return cls(**values)
