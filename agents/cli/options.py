"""The ``segarm`` command's option types, and options generated from a config dataclass (:func:`add_options`).

Nothing here imports torch: ``segarm --help`` builds every parser from it.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import types
import typing


def _integer(minimum: int):
    """An argparse type: an integer >= ``minimum`` (argparse names the option in its error)."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}, got {value}")
        return value

    parse.__name__ = f"integer >= {minimum}"
    return parse


POSITIVE, NON_NEGATIVE = _integer(1), _integer(0)


def NON_NEGATIVE_FLOAT(text: str) -> float:  # noqa: N802 (an argparse type, named as the others)
    """An argparse type: a finite number >= 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text!r}") from None
    if not 0.0 <= value < float("inf"):
        raise argparse.ArgumentTypeError(f"expected a finite number >= 0, got {value}")
    return value


def setting(text: str) -> tuple[str, object]:
    """An argparse type: ``KEY=VALUE``, the value a Python literal (``0.02``, ``20``, ``True``) or else a string."""
    key, sep, value = text.partition("=")
    if not sep or not key.isidentifier():
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    try:
        return key, ast.literal_eval(value)
    except (ValueError, SyntaxError):
        return key, value


setting.__name__ = "KEY=VALUE"


def option(default=None, help: str = "", *, type=None, metavar: str | None = None):
    """A config field that is a command-line option: its default, its help, and the argparse ``type`` that parses
    one value where the annotation's own (``int``, ``float``, ``str``) would not do (:data:`POSITIVE`, ...)."""
    metadata = {k: v for k, v in (("help", help), ("type", type), ("metavar", metavar)) if v is not None}
    if isinstance(default, list):
        return dataclasses.field(default_factory=lambda: list(default), metadata=metadata)
    return dataclasses.field(default=default, metadata=metadata)


def flag(name: str) -> str:
    """The option of the field ``name``: ``num_segments`` -> ``--num-segments``."""
    return "--" + name.replace("_", "-")


def _shown(default) -> str:
    return " ".join(map(str, default)) if isinstance(default, list) else str(default)


def add_options(parser: argparse.ArgumentParser, config: type) -> None:
    """One option per field of the dataclass ``config`` (:func:`option`): ``bool`` a flag (default False),
    ``list[X]`` one or more values, ``Literal[...]`` (or a list of them) its values as the choices, ``X | None``
    as ``X`` with the default None; the help gets the default where it does not say it."""
    hints = typing.get_type_hints(config)
    for f in dataclasses.fields(config):
        default = f.default_factory() if f.default is dataclasses.MISSING else f.default
        help_text = f.metadata.get("help", "")
        if not (default is None or default is False or default == []) and "default" not in help_text:
            help_text = f"{help_text} (default {_shown(default)})" if help_text else f"default {_shown(default)}"
        kwargs: dict = {"dest": f.name, "default": default, "help": help_text}
        hint = hints[f.name]
        if hint is bool:
            if default is not False:
                raise TypeError(f"{config.__name__}.{f.name}: a flag's default is False")
            parser.add_argument(flag(f.name), action="store_true", **kwargs)
            continue
        if typing.get_origin(hint) in (typing.Union, types.UnionType):  # (X | None)
            hint, = (a for a in typing.get_args(hint) if a is not type(None))
        if typing.get_origin(hint) is list:
            kwargs["nargs"] = "+"
            hint, = typing.get_args(hint)
        if typing.get_origin(hint) is typing.Literal:
            kwargs["choices"] = typing.get_args(hint)
            hint = type(kwargs["choices"][0])
        kwargs["type"] = f.metadata.get("type", hint)
        if "metavar" in f.metadata:
            kwargs["metavar"] = f.metadata["metavar"]
        parser.add_argument(flag(f.name), **kwargs)
