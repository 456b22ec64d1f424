"""A griffe extension for the API reference: the reStructuredText in prrs's docstrings.

The docstrings are numpy-style where they have sections, and their text uses a few
reStructuredText constructs that Markdown does not know. Before mkdocstrings renders a
docstring, this extension rewrites:

- roles (``:class:`x` ``, ``:func:``, ``:meth:``, ``:attr:``, ``:mod:``, ``:data:``,
  ``:obj:``, ``:exc:``, ``:const:``; ``~`` shows the last name only) into cross-references
  that become links where the target is in the reference and stay plain code otherwise,
  so a reference to an undocumented helper never fails the strict build;
- ``.. math::`` directives (on one line or as an indented block) into display math for
  pymdownx.arithmatex, and ``:math:`x` `` into inline math;
- a paragraph ending in ``::`` and the indented block after it into a fenced code block;
- an aligned list of ``name: text`` lines (two or more, continuation lines indented under
  the text) into a bulleted list, so that Markdown does not run them into one paragraph.

Loaded by mkdocs.yml (``extensions: [docs/griffe_rst.py:RstMarkup]``); nothing else uses it.
"""

from __future__ import annotations

import html
import re
import textwrap
from typing import Any

import griffe

_ROLE = re.compile(r":(?:py:)?(class|func|meth|attr|mod|data|obj|exc|const):`(?P<body>[^`]+)`")
_MATH_ROLE = re.compile(r":math:`(?P<tex>[^`]+)`")
_MATH = re.compile(r"^(?P<indent>[ \t]*)\.\. math::[ \t]*(?P<first>.*)$")
_FIELD = re.compile(r"^(?P<indent> *)(?P<name>[A-Za-z_][\w.]*):(?P<gap> +)(?P<text>\S.*)$")


class RstMarkup(griffe.Extension):
    """Rewrite each docstring's reStructuredText into Markdown (see the module docstring)."""

    def on_package(self, *, pkg: griffe.Module, **kwargs: Any) -> None:
        # Once the whole package is loaded, so that names resolve against its members.
        _walk(pkg, set())


def _walk(obj: griffe.Object, seen: set[str]) -> None:
    if obj.path in seen:
        return
    seen.add(obj.path)
    if obj.docstring is not None:
        obj.docstring.value = rewrite(obj.docstring.value, obj)
    for member in obj.members.values():
        if not member.is_alias:
            _walk(member, seen)  # type: ignore[arg-type]


def rewrite(text: str, obj: griffe.Object | None = None) -> str:
    """The docstring ``text`` of ``obj`` in the Markdown mkdocstrings renders."""
    text = _field_lists(_literal_blocks(_math_blocks(text)))
    text = _MATH_ROLE.sub(lambda m: rf"\({m['tex']}\)", text)
    return _ROLE.sub(lambda m: _reference(m["body"], obj), text)


def _reference(body: str, obj: griffe.Object | None) -> str:
    """``title <target>``, ``~a.b.c`` or ``a.b.c`` as an optional cross-reference."""
    title = None
    m = re.fullmatch(r"(?P<title>.*?)\s*<(?P<target>[^<>]+)>", body)
    if m:
        title, body = m["title"], m["target"]
    short = body.startswith("~")
    target = body.lstrip("~").lstrip(".")
    if title is None:
        title = target.rsplit(".", 1)[-1] if short else target
    identifier = _resolve(target, obj)
    return (
        f'<autoref identifier="{html.escape(identifier)}" optional>'
        f"<code>{html.escape(title)}</code></autoref>"
    )


def _resolve(target: str, obj: griffe.Object | None) -> str:
    """A name as written in a docstring, made absolute where one of the enclosing
    objects (the object itself, its class, its module) has a member of that name."""
    head = target.split(".", 1)[0]
    scope = obj
    while scope is not None:
        try:
            if head in scope.members:
                return f"{scope.path}.{target}"
        except Exception:  # an alias that cannot be resolved: keep the name as written
            return target
        scope = scope.parent
    return target


def _math_blocks(text: str) -> str:
    """``.. math:: x`` (and the lines indented under it) as a ``$$`` display block."""
    lines = text.split("\n")
    out: list[str] = []
    i = 0
    while i < len(lines):
        m = _MATH.match(lines[i])
        if not m:
            out.append(lines[i])
            i += 1
            continue
        indent = len(m["indent"].expandtabs())
        body = [m["first"]] if m["first"].strip() else []
        i += 1
        while i < len(lines) and (
            (not lines[i].strip() and not body)
            or (lines[i].strip() and len(lines[i]) - len(lines[i].lstrip()) > indent)
        ):
            if lines[i].strip():
                body.append(lines[i].strip())
            i += 1
        out += ["", m["indent"] + "$$", *(m["indent"] + b for b in body), m["indent"] + "$$", ""]
    return "\n".join(out)


def _literal_blocks(text: str) -> str:
    """A paragraph that ends in ``::`` followed by an indented block: the block fenced as
    Python (the docstrings' literal blocks are code examples)."""
    lines = text.split("\n")
    out: list[str] = []
    i = 0
    while i < len(lines):
        line = lines[i]
        if not line.rstrip().endswith("::") or line.strip().startswith(".."):
            out.append(line)
            i += 1
            continue
        indent = len(line) - len(line.lstrip())
        stripped = line.rstrip()[:-2].rstrip()
        j = i + 1
        while j < len(lines) and not lines[j].strip():
            j += 1
        block: list[str] = []
        k = j
        while k < len(lines) and (
            not lines[k].strip() or len(lines[k]) - len(lines[k].lstrip()) > indent
        ):
            block.append(lines[k])
            k += 1
        while block and not block[-1].strip():
            block.pop()
        if j == i + 1 or not block:  # not a literal block after all
            out.append(line)
            i += 1
            continue
        pad = " " * indent
        out += [pad + stripped + (":" if stripped else ""), ""]
        code = textwrap.dedent("\n".join(block)).split("\n")
        out += [pad + "```python", *(pad + b for b in code), pad + "```", ""]
        i = k
    return "\n".join(out)


def _field_lists(text: str) -> str:
    """Runs of two or more ``name: text`` lines at one indentation (each item's wrapped
    lines indented deeper) as a Markdown list: ``- `name`: text``."""
    lines = text.split("\n")
    out: list[str] = []
    i = 0
    fenced = False
    while i < len(lines):
        if lines[i].lstrip().startswith("```"):
            fenced = not fenced
        if fenced or lines[i].lstrip().startswith("```"):
            out.append(lines[i])
            i += 1
            continue
        items: list[tuple[str, list[str]]] = []
        j = i
        indent = None
        while j < len(lines):
            m = _FIELD.match(lines[j])
            if not m or (indent is not None and m["indent"] != indent):
                break
            indent = m["indent"]
            body = [m["text"]]
            j += 1
            while (
                j < len(lines)
                and lines[j].strip()
                and (len(lines[j]) - len(lines[j].lstrip()) > len(indent))
            ):
                body.append(lines[j].strip())
                j += 1
            items.append((m["name"], body))
        if len(items) < 2 or indent is None:
            out.append(lines[i])
            i += 1
            continue
        if out and out[-1].strip():
            out.append("")
        out += [f"{indent}- `{name}`: {' '.join(body)}" for name, body in items]
        if j < len(lines) and lines[j].strip():
            out.append("")
        i = j
    return "\n".join(out)
