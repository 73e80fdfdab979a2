"""Typed job configs that make their own command-line flags, help and saved record.

A job's config is a dataclass; each field's docstring (the string right under it, as
PEP 257 writes attribute docstrings) is its ``--help`` text, its default is the flag's
default, and :func:`option` (the field's ``metadata``) says how the flag is spelled and
parsed. :func:`add_arguments` adds one argparse flag per field, :func:`from_args` builds
the config from the parsed flags (:func:`given` names the ones the user typed), and
:func:`record` is the config as a JSON-ready dict, for the files a job writes::

    @dataclass(frozen=True)
    class Job:
        hz: float = field(default=10.0, metadata=option(type=positive_float))
        \"\"\"frame rate to track at\"\"\"

A small helper over :func:`dataclasses.fields` rather than a library (tyro): the
commands stay argparse sub-parsers with argparse's one-line usage errors (exit 2) and
the project's range-checking flag types (``flowmot.cli.args``), and nothing is added
to the install.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import functools
import importlib
import inspect
import textwrap
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

_KEY = "flowmot.config"


class RegistryChoices(Sequence[str]):
    """The names of ``module.attr`` (a :class:`flowmot.registry.Registry`) matching ``where``,
    read when argparse first needs them.

    ``flowmot --help`` builds every sub-command's parser; a choices list built from the
    flow estimator registry would import its module for it, and a list built at import
    would miss entries registered later (tests register toys). This imports the
    registry's module only when a sub-command's own help is shown or a value is checked —
    provided the argument has a ``metavar`` (argparse iterates the choices of an argument
    without one as soon as it is added) and names them in its help as ``%(choices)s``.
    """

    def __init__(self, module: str, attr: str, **where: Any) -> None:
        self.module, self.attr, self.where = module, attr, where

    def _names(self) -> tuple[str, ...]:
        registry = getattr(importlib.import_module(self.module), self.attr)
        return registry.names(**self.where)

    def __getitem__(self, index):  # type: ignore[override]
        return self._names()[index]

    def __len__(self) -> int:
        return len(self._names())

    def __iter__(self) -> Iterator[str]:
        return iter(self._names())

    def __contains__(self, name: object) -> bool:
        return name in self._names()


def option(*, flag: str | None = None, type: Callable[[str], Any] | None = None,  # noqa: A002
           choices: Sequence[str] | None = None, metavar: str | None = None,
           negate: str | None = None, convert: Callable[[Any], Any] | None = None,
           default_text: str | None = None, cli: bool = True) -> dict[str, Any]:
    """A field's flag, as ``dataclasses.field(metadata=option(...))``.

    Args:
        flag: the flag's spelling (default ``--field-name``).
        type: argparse type of the value (a checked number type, ``Path``, ...).
        choices, metavar: argparse's; with both, the help names the choices where the
            docstring says ``{choices}`` (else at its end).
        negate: for a bool field that defaults to True, the flag that makes it False
            (``--no-cache``); a bool field defaulting to False is a ``store_true`` flag.
        convert: parsed value -> field value (``"1,2"`` -> ``(1, 2)``).
        default_text: the default as the help states it (default: the field's value).
        cli: ``False``: the field is in the record but has no flag.
    """
    return {_KEY: {"flag": flag, "type": type, "choices": choices, "metavar": metavar,
                   "negate": negate, "convert": convert, "default_text": default_text,
                   "cli": cli}}


def _spec(field: dataclasses.Field) -> dict[str, Any]:
    return field.metadata.get(_KEY) or option()[_KEY]


@functools.cache
def field_docs(cls: type) -> dict[str, str]:
    """Each field's docstring (the string literal right under its annotation), one line."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        body = ast.parse(textwrap.dedent(inspect.getsource(klass))).body[0].body
        for node, after in zip(body, body[1:], strict=False):
            if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) \
                    and isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant) \
                    and isinstance(after.value.value, str):
                docs[node.target.id] = " ".join(after.value.value.split())
    return docs


def _default(field: dataclasses.Field) -> Any:
    if field.default is not dataclasses.MISSING:
        return field.default
    if field.default_factory is not dataclasses.MISSING:
        return field.default_factory()
    return dataclasses.MISSING


def _help(field: dataclasses.Field, doc: str) -> str:
    spec = _spec(field)
    text = doc.replace("%", "%%")
    if spec["choices"] is not None and spec["metavar"] is not None:
        text = (text.replace("{choices}", "%(choices)s") if "{choices}" in text
                else text + ": %(choices)s")
    default = _default(field)
    if spec["default_text"] is not None:
        return text + f" (default: {spec['default_text']})"
    elif default is dataclasses.MISSING or isinstance(default, bool) or default is None \
            or default == ():
        shown = None
    else:
        shown = f"{default:g}" if isinstance(default, float) else str(default)
    return text + (f" (default {shown})" if shown is not None else "")


def config_fields(cls: type, skip: Iterable[str] = ()) -> list[dataclasses.Field]:
    """The fields of ``cls`` that have a flag, in declaration order."""
    skip = set(skip)
    return [f for f in dataclasses.fields(cls) if _spec(f)["cli"] and f.name not in skip]


def add_arguments(parser: argparse.ArgumentParser, cls: type,
                  skip: Iterable[str] = ()) -> None:
    """One flag per field of ``cls`` (except ``skip``), help from the field docstrings.

    A flag not given leaves no attribute on the parsed namespace (``argparse.SUPPRESS``),
    so :func:`given` can tell a typed default from an untyped one.
    """
    docs = field_docs(cls)
    for field in config_fields(cls, skip):
        spec = _spec(field)
        help_text = _help(field, docs.get(field.name, ""))
        if isinstance(_default(field), bool):
            negative = _default(field) is True
            flag = spec["negate"] if negative else spec["flag"]
            flag = flag or "--" + field.name.replace("_", "-")
            parser.add_argument(flag, dest=field.name, default=argparse.SUPPRESS,
                                action="store_false" if negative else "store_true",
                                help=help_text)
            continue
        flag = spec["flag"] or "--" + field.name.replace("_", "-")
        kwargs: dict[str, Any] = {"dest": field.name, "default": argparse.SUPPRESS,
                                  "help": help_text}
        if spec["choices"] is None:  # argparse's own shows {a,b,c} for choices
            kwargs["metavar"] = flag.lstrip("-").replace("-", "_").upper()
        for key in ("type", "choices", "metavar"):
            if spec[key] is not None:
                kwargs[key] = spec[key]
        parser.add_argument(flag, **kwargs)


def given(cls: type, args: argparse.Namespace) -> dict[str, Any]:
    """The fields whose flag was on the command line, converted to field values."""
    out = {}
    for field in config_fields(cls):
        if hasattr(args, field.name):
            value = getattr(args, field.name)
            convert = _spec(field)["convert"]
            out[field.name] = convert(value) if convert is not None else value
    return out


def from_args(cls: type, args: argparse.Namespace, **fixed: Any) -> Any:
    """``cls`` from the parsed flags (defaults where a flag was not given) and ``fixed``."""
    return cls(**{**given(cls, args), **fixed})


def _plain(value: Any) -> Any:
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    return value


def record(config: Any) -> dict[str, Any]:
    """The config as a JSON-ready dict (``dataclasses.asdict``; paths as strings, tuples
    as lists): what a job writes into its run record or checkpoint."""
    return _plain(dataclasses.asdict(config))
