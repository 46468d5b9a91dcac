"""Command-line flags generated from the config dataclasses of :mod:`actnerf_lite.configs`.

``add_config_flags(parser, LoopConfig)`` gives every field a flag (``object_size`` is
``--object-size``; a nested config's fields are prefixed by its field, ``--planner.k``; a bool is
``--flag/--no-flag``; a tuple takes several values), its help the field's comment in the source
(parsed once with :mod:`ast` and :mod:`tokenize`) and its defaults, real and fast
(:func:`actnerf_lite.configs.default_text`'s form). ``config_from_args(args, LoopConfig)`` makes
the config of the flags given; the others keep their defaults, read when the config is made.

A short generator of our own rather than tyro or simple-parsing: the kit's commands are argparse
sub-commands that also take flags of their own and keep older spellings (``--size``,
``--candidates``), and the help must show the fast mode's defaults beside the real ones; both
libraries build the parser themselves. Like :mod:`actnerf_lite.configs` it imports neither
torch nor MuJoCo, so ``--help`` stays instant.
"""
from __future__ import annotations

import argparse
import ast
import functools
import inspect
import io
import os
import tokenize
import typing
from dataclasses import Field, fields, is_dataclass, replace
from typing import Any, Callable


def _dest(cls: type, prefix: str, path: str = "") -> str:
    """The ``dest`` of a config flag: apart from the command's own flags and other configs' flags."""
    return f"cfg:{cls.__name__}:{prefix}{path}"


@functools.lru_cache(maxsize=None)
def _comments(path: str) -> dict[str, dict[str, str]]:
    """{class name: {field name: its comment}} of a source file: the comment at the end of the
    field's line, after the ``#`` / ``#:`` lines right above it."""
    source = open(path, encoding="utf-8").read()
    by_line: dict[int, str] = {}
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.COMMENT:
            by_line[tok.start[0]] = tok.string.lstrip("#:").strip()
    lines = source.splitlines()
    out: dict[str, dict[str, str]] = {}
    for node in ast.walk(ast.parse(source)):
        if not isinstance(node, ast.ClassDef):
            continue
        docs = out.setdefault(node.name, {})
        for stmt in node.body:
            if isinstance(stmt, ast.AnnAssign) and isinstance(stmt.target, ast.Name):
                above, n = [], stmt.lineno - 1
                while n in by_line and lines[n - 1].lstrip().startswith("#"):
                    above.insert(0, by_line[n])
                    n -= 1
                inside = [by_line[k] for k in range(stmt.lineno, stmt.end_lineno + 1) if k in by_line]
                docs[stmt.target.id] = " ".join([*above, *inside])
    return out


def field_doc(cls: type, name: str) -> str:
    """The comment of field ``name`` of dataclass ``cls`` (or of the base class stating it); ''
    when it has none."""
    for klass in cls.__mro__:
        if not is_dataclass(klass) or name not in getattr(klass, "__annotations__", {}):
            continue
        try:
            path = inspect.getsourcefile(klass)
        except TypeError:
            return ""
        return _comments(path).get(klass.__name__, {}).get(name, "") if path else ""
    return ""


def _made(make: Callable[[], Any], fast: bool):
    """``make()`` (a config class or a function making one) in the real or the fast mode (for the
    help's defaults)."""
    old = os.environ.get("ACTNERF_FAST")
    os.environ["ACTNERF_FAST"] = "1" if fast else "0"
    try:
        return make()
    finally:
        if old is None:
            del os.environ["ACTNERF_FAST"]
        else:
            os.environ["ACTNERF_FAST"] = old


def _unwrap(hint) -> tuple[Any, bool]:
    """The type without ``| None``, and whether None was allowed."""
    args = typing.get_args(hint)
    if type(None) in args:
        rest = [a for a in args if a is not type(None)]
        return (rest[0] if len(rest) == 1 else typing.Union[tuple(rest)]), True
    return hint, False


def _shown(value) -> str:
    return " ".join(map(str, value)) if isinstance(value, tuple) else str(value)


def _flag_name(path: str) -> str:
    return "--" + ".".join(part.replace("_", "-") for part in path.split("."))


def config_fields(cls: type, prefix: str = ""):
    """``(path, field, type, owner class)`` of every leaf field of ``cls``, nested configs
    flattened (``"planner.k"``), in the order the classes state them."""
    hints = typing.get_type_hints(cls)
    for f in fields(cls):
        hint, _ = _unwrap(hints[f.name])
        if is_dataclass(hint):
            yield from config_fields(hint, f"{prefix}{f.name}.")
        else:
            yield f"{prefix}{f.name}", f, hints[f.name], cls


def _argparse_kwargs(f: Field, hint) -> dict:
    base, _ = _unwrap(hint)
    origin = typing.get_origin(base)
    kw: dict[str, Any] = {}
    if base is bool:
        kw["action"] = argparse.BooleanOptionalAction
    elif origin is tuple:
        args = typing.get_args(base)
        item = args[0] if args else str
        kw.update(type=item, nargs="+" if len(args) == 2 and args[1] is Ellipsis else len(args))
    elif base in (int, float, str):
        kw["type"] = base
    else:
        raise TypeError(f"no flag for field {f.name} of type {hint}")
    if "choices" in f.metadata:
        kw["choices"] = f.metadata["choices"]
    return kw


def add_config_flags(parser: argparse.ArgumentParser, cls: type, prefix: str = "",
                     flags: dict[str, dict] | None = None, skip: tuple[str, ...] = (),
                     make: Callable[[], Any] | None = None, title: str | None = None) -> None:
    """Add a flag for every field of config class ``cls`` (nested configs too, as prefixed flags in
    an argument group of their own) to ``parser``.

    Args:
        prefix: put before every flag and path (``"table3."``: ``--table3.n-cases``).
        flags: by path (``"object_size"``, ``"planner.measure"``): argparse settings that replace
            the generated ones, e.g. ``{"option_strings": ["--size", "--object-size"]}`` (older
            spellings), ``choices`` or ``help`` (the defaults are added to it).
        skip: paths that get no flag (the command sets them itself).
        make: the command's default config (None: ``cls()``), for the defaults shown; pass the same
            to :func:`config_from_args` as ``base``.
        title: an argument group of this title for the top-level fields (None: the parser's own).
    """
    flags = flags or {}
    real, fast = _made(make or cls, False), _made(make or cls, True)
    groups: dict[str, argparse._ArgumentGroup] = {}
    for path, f, hint, owner in config_fields(cls):
        if path in skip:
            continue
        head = path.rpartition(".")[0]
        if not head and title is not None and "" not in groups:
            groups[""] = parser.add_argument_group(title)
        target = groups.get("", parser)
        if head:
            if head not in groups:
                nested = functools.reduce(getattr, head.split("."), real)
                doc = (type(nested).__doc__ or "").strip().split("\n\n")[0]
                groups[head] = parser.add_argument_group(f"--{prefix}{head}.* ({type(nested).__name__})",
                                                         " ".join(doc.split()))
            target = groups[head]
        r = functools.reduce(getattr, path.split("."), real)
        q = functools.reduce(getattr, path.split("."), fast)
        default = f"default {_shown(r)}" if r == q else f"default {_shown(r)}, fast {_shown(q)}"
        kw = {**_argparse_kwargs(f, hint), **flags.get(path, {})}
        names = kw.pop("option_strings", [_flag_name(prefix + path)])
        doc = kw.pop("help", field_doc(owner, f.name))
        kw["help"] = (f"{doc} ({default})" if doc else default).replace("%", "%%")
        if kw.get("action") is None and "choices" not in kw:
            kw.setdefault("metavar", f.name.upper())
        target.add_argument(*names, dest=_dest(cls, prefix, path), default=None, **kw)


def given_flags(args: argparse.Namespace, cls: type, prefix: str = "") -> dict[str, Any]:
    """{path: value} of the flags of config class ``cls`` (added with ``prefix``) that the command
    line set."""
    start = _dest(cls, prefix)
    return {k[len(start):]: v for k, v in vars(args).items() if k.startswith(start) and v is not None}


def config_from_args(args: argparse.Namespace, cls: type, prefix: str = "", base=None, **values):
    """The config of class ``cls`` with the flags that were given (from :func:`add_config_flags`
    with the same ``prefix``), over ``base`` (None: ``cls()``, the defaults read now) and the
    keyword ``values`` (paths with ``__`` for dots, e.g. ``planner__measure``)."""
    given = {k.replace("__", "."): v for k, v in values.items()}
    given.update(given_flags(args, cls, prefix))
    return with_values(base if base is not None else cls(), given)


def with_values(config, values: dict[str, Any]):
    """``config`` with the values of ``{path: value}`` set, nested configs replaced from their own
    current values (so a nested default of the parent, e.g. ``RecoveryConfig.loop()``, stays);
    lists become tuples."""
    hints = typing.get_type_hints(type(config))
    changes: dict[str, Any] = {}
    nested: dict[str, dict[str, Any]] = {}
    for path, value in values.items():
        head, _, rest = path.partition(".")
        if rest:
            nested.setdefault(head, {})[rest] = value
        else:
            if head not in hints:
                raise KeyError(f"{type(config).__name__} has no setting {head!r}")
            changes[head] = tuple(value) if isinstance(value, list) else value
    for head, sub in nested.items():
        if head not in hints:
            raise KeyError(f"{type(config).__name__} has no setting {head!r}")
        changes[head] = with_values(getattr(config, head), sub)
    return replace(config, **changes) if changes else config

