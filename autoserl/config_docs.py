"""What each field of a config dataclass means, read from the class's own documentation.

The configs document their fields in one of two ways: an ``Args:`` section in the class
docstring (:class:`~autoserl.trainer.TrainConfig`,
:class:`~autoserl.intervention.InterventionConfig`) or a string literal under each field
(:class:`~autoserl.learner.SACConfig`). ``autoserl train --help`` shows the first sentence of
either next to every flag, so a flag's help and the API docs never drift apart.
"""

from __future__ import annotations

import ast
import functools
import inspect
import re
import textwrap
from collections.abc import Mapping
from dataclasses import fields
from types import MappingProxyType

_ARG_LINE = re.compile(r"^(\w+):\s*(.*)$")
_ABBREVIATIONS = ("e.g.", "i.e.", "cf.", "vs.")
_SENTENCE_END = re.compile(r"(?<![.:])[.!?](?=\s+[A-Z(`\"]|\s*$)")


def _args_section(doc: str) -> dict[str, str]:
    """``name: text`` entries of a Google-style ``Args:`` section, continuation lines joined."""
    docs: dict[str, str] = {}
    lines = inspect.cleandoc(doc).splitlines()
    try:
        start = next(i for i, line in enumerate(lines) if line.strip() == "Args:")
    except StopIteration:
        return docs
    name = None
    indent = None
    for line in lines[start + 1:]:
        if not line.strip():
            continue
        depth = len(line) - len(line.lstrip())
        if indent is None:
            indent = depth
        if depth < indent:  # the section ended (a dedented paragraph or heading)
            break
        match = _ARG_LINE.match(line.strip())
        if depth == indent and match:
            name = match.group(1)
            docs[name] = match.group(2)
        elif name is not None:
            docs[name] += " " + line.strip()
    return docs


def _attribute_docstrings(cls) -> dict[str, str]:
    """String literals written right under annotated fields (``x: int = 1``, then a string)."""
    try:
        source = textwrap.dedent(inspect.getsource(cls))
    except (OSError, TypeError):
        return {}
    body = ast.parse(source).body[0].body  # type: ignore[attr-defined]
    docs = {}
    for node, after in zip(body, body[1:]):
        if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)
                and isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant)
                and isinstance(after.value.value, str)):
            docs[node.target.id] = " ".join(after.value.value.split())
    return docs


@functools.cache  # a parser asks once per flag; reading the class's source each time is slow
def field_docs(cls) -> Mapping[str, str]:
    """Each documented field of the dataclass ``cls`` and its text, whitespace collapsed
    (read-only: the mapping is shared between callers)."""
    docs = _args_section(cls.__doc__ or "")
    docs.update(_attribute_docstrings(cls))
    known = {f.name for f in fields(cls)}
    return MappingProxyType({name: " ".join(text.split()) for name, text in docs.items()
                             if name in known})


def first_sentence(text: str) -> str:
    """Up to the first full stop that ends a sentence (not one inside ``e.g.`` or ``...``)."""
    for match in _SENTENCE_END.finditer(text):
        if not text[:match.end()].endswith(_ABBREVIATIONS):
            return text[:match.end()]
    return text


def flag_help(cls, name: str, default) -> str:
    """An argparse help string for field ``name``: its first sentence in plain text (no reST
    roles or double backticks) and the default; ``%`` escaped for argparse."""
    text = first_sentence(field_docs(cls).get(name, ""))
    text = re.sub(r":\w+:`~?([^`]+)`", r"\1", text).replace("``", "`")
    text = f"{text} (default {default})" if text else f"default {default}"
    return text.replace("%", "%%")
