"""A tiny dataclass -> argparse bridge: one typed config per entry point.

Each field of a config dataclass becomes a ``--flag`` (underscores become dashes). The help text
is the attribute docstring written under the field, CleanRL/tyro style::

    @dataclass
    class AvoidConfig:
        lr: float = 5e-5
        \"\"\"Adam learning rate (paper, Table 8)\"\"\"

Supported field types: int, float, str, bool (``--x`` / ``--no-x``), pathlib.Path, ``Literal``
choices and ``Optional`` of any of these (pass ``none`` for None).
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import textwrap
import types
import typing
from pathlib import Path
from typing import Any, Sequence, TypeVar

C = TypeVar("C")


def field_docs(cls: type) -> dict[str, str]:
    """Attribute docstrings of a dataclass: the string literal right after each field."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        try:
            source = textwrap.dedent(inspect.getsource(klass))
        except (OSError, TypeError):
            continue
        body = ast.parse(source).body[0].body  # type: ignore[attr-defined]
        for node, nxt in zip(body, body[1:] + [None]):
            if (
                isinstance(node, ast.AnnAssign)
                and isinstance(node.target, ast.Name)
                and isinstance(nxt, ast.Expr)
                and isinstance(nxt.value, ast.Constant)
                and isinstance(nxt.value.value, str)
            ):
                docs[node.target.id] = " ".join(nxt.value.value.split())
    return docs


def _unwrap_optional(tp: Any) -> tuple[Any, bool]:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1 and len(typing.get_args(tp)) == 2:
            return args[0], True
        raise TypeError(f"unsupported union type {tp!r}")
    return tp, False


def _converter(tp: Any, optional: bool):
    def convert(text: str):
        if optional and text.lower() in ("none", "null", ""):
            return None
        if typing.get_origin(tp) is typing.Literal:
            choices = typing.get_args(tp)
            for choice in choices:
                if str(choice) == text:
                    return choice
            raise argparse.ArgumentTypeError(f"{text!r} is not one of {', '.join(map(str, choices))}")
        if tp is Path:
            return Path(text)
        if tp in (int, float, str):
            return tp(text)
        raise TypeError(f"unsupported config field type {tp!r}")

    convert.__name__ = getattr(tp, "__name__", str(tp))
    return convert


def build_parser(cls: type, prog: str | None = None, description: str | None = None) -> argparse.ArgumentParser:
    """An argparse parser with one flag per field of the dataclass ``cls``."""
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    hints = typing.get_type_hints(cls)
    docs = field_docs(cls)
    parser = argparse.ArgumentParser(
        prog=prog,
        description=description if description is not None else inspect.cleandoc(cls.__doc__ or ""),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    for f in dataclasses.fields(cls):
        flag = "--" + f.name.replace("_", "-")
        tp, optional = _unwrap_optional(hints[f.name])
        if f.default is not dataclasses.MISSING:
            default = f.default
        elif f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
            default = f.default_factory()  # type: ignore[misc]
        else:
            default = None
        helptext = docs.get(f.name, "").replace("%", "%%")  # argparse %-formats help strings
        required = f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING  # type: ignore[misc]
        if tp is bool and not optional:
            parser.add_argument(flag, dest=f.name, action=argparse.BooleanOptionalAction, default=default, help=helptext)
            continue
        kwargs: dict[str, Any] = dict(dest=f.name, type=_converter(tp, optional), default=default, help=helptext)
        if typing.get_origin(tp) is typing.Literal:
            kwargs["metavar"] = "{" + ",".join(map(str, typing.get_args(tp))) + "}"
        if required:
            kwargs["required"] = True
        parser.add_argument(flag, **kwargs)
    return parser


def parse(cls: type[C], argv: Sequence[str] | None, prog: str | None = None) -> C:
    """Parse ``argv`` (None: sys.argv[1:]) into an instance of the dataclass ``cls``."""
    ns = build_parser(cls, prog=prog).parse_args(argv)
    return cls(**vars(ns))


def to_dict(cfg: Any) -> dict[str, Any]:
    """A JSON-friendly dict of a config (paths become strings)."""
    out = {}
    for k, v in dataclasses.asdict(cfg).items():
        out[k] = str(v) if isinstance(v, Path) else v
    return out
