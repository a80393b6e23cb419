"""Render a few docstrings that are not valid reST, without editing the code.

Each fix names the object it applies to and what it does, so that it can be dropped once the
docstring itself is fixed (a fix whose object no longer needs it changes nothing). The
offending docstrings are listed in ``docs/README.md``.

- aligned two-column lists (````key``   text`` with continuation lines indented to the text)
  become definition lists: ``seqmarl.sequential.encoding``, ``seqmarl.zoo.hyperparams``;
- the simple table of ``seqmarl.envs.families`` whose first column is wider than its border is
  re-laid out with borders that fit;
- ``|V_mha|`` in the comment of ``RegularizedAttentionPolicy.regularizer_stats`` reads as a
  substitution reference: it becomes a literal;
- ``SequentialEnv``'s ``reset`` / ``step`` / ``render`` / ``close`` have no docstring and
  would inherit Gymnasium's (Markdown-flavoured, not reST): they get a one-line pointer.

Docstrings also name objects by their short name (``:class:`SubprocEnvBatch```), relative to
the module that defines them; documented under another module (a re-export), such a reference
would not resolve. :func:`resolve_short_names` links it when exactly one documented ``seqmarl``
object ends with that name.
"""

from __future__ import annotations

import re
from typing import Any

from sphinx.application import Sphinx

_KEY = re.compile(r"^(``[^`]+``(?:,\s*``[^`]+``)*)(?:\s{2,}(\S.*))?$")
_BORDER = re.compile(r"^=+(?: +=+)+\s*$")


def aligned_lists_to_definitions(lines: list[str]) -> list[str]:
    """````key``   text`` blocks (text continued on lines indented to it) → definition lists."""
    out: list[str] = []
    i = 0
    while i < len(lines):
        match = _KEY.match(lines[i])
        if match is None:
            out.append(lines[i])
            i += 1
            continue
        key, text = match.group(1), match.group(2)
        body = [text] if text else []
        i += 1
        while i < len(lines) and lines[i].startswith(" ") and lines[i].strip():
            body.append(lines[i].strip())
            i += 1
        out.append(key)
        out.extend(f"    {line}" for line in body)
        if i < len(lines) and lines[i].strip() and not _KEY.match(lines[i]):
            out.append("")  # the list ends before a paragraph
    return out


def _cells(line: str, n_cols: int) -> list[str]:
    """The cells of a table row: split at 2+ spaces, then after a literal that overflows its column."""
    cells = re.split(r"\s{2,}", line.strip())
    k = 0
    while len(cells) < n_cols and k < len(cells):
        head, sep, tail = cells[k].partition("`` ")
        if sep and tail:
            cells[k : k + 1] = [head + "``", tail]
        k += 1
    return cells


def relayout_simple_tables(lines: list[str]) -> list[str]:
    """Simple tables (``===`` borders, cells split by 2+ spaces) with borders that fit the cells."""
    out: list[str] = []
    i = 0
    while i < len(lines):
        if not _BORDER.match(lines[i]):
            out.append(lines[i])
            i += 1
            continue
        # the table: from this border to the third border (top, under the header, bottom)
        block: list[list[str] | None] = []
        borders, j, n_cols = 0, i, len(lines[i].split())
        while j < len(lines) and borders < 3:
            if _BORDER.match(lines[j]):
                borders += 1
                block.append(None)
            else:
                block.append(_cells(lines[j], n_cols))
            j += 1
        if borders < 3:
            out.extend(lines[i:j])
            i = j
            continue
        rows = [r for r in block if r is not None]
        n_cols = max(len(r) for r in rows)
        widths = [max(len(r[c]) if c < len(r) else 0 for r in rows) for c in range(n_cols)]
        border = "  ".join("=" * w for w in widths)
        for row in block:
            if row is None:
                out.append(border)
            else:
                out.append("  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=False)).rstrip())
        i = j
    return out


_ALIGNED_LISTS = {"seqmarl.sequential.encoding", "seqmarl.zoo.hyperparams"}
_TABLES = {"seqmarl.envs.families"}
_GYMNASIUM_METHODS = {"reset", "step", "render", "close"}


def fix_docstring(app: Sphinx, what: str, name: str, obj: Any, options: Any, lines: list[str]) -> None:
    if what == "module" and name in _ALIGNED_LISTS:
        lines[:] = aligned_lists_to_definitions(lines)
    elif what == "module" and name in _TABLES:
        lines[:] = relayout_simple_tables(lines)
    elif name.endswith("RegularizedAttentionPolicy.regularizer_stats"):
        lines[:] = [line.replace("|V_mha|", "``|V_mha|``") for line in lines]
    elif what == "method" and name.rpartition(".")[2] in _GYMNASIUM_METHODS:
        owner = name.rpartition(".")[0].rpartition(".")[2]
        qualname = getattr(obj, "__qualname__", "")
        if owner == "SequentialEnv" and qualname.startswith("SequentialEnv.") and not getattr(obj, "__doc__", None):
            method = name.rpartition(".")[2]
            lines[:] = [
                f"Gymnasium's ``Env.{method}``; what the sequential env returns is described in the class "
                "docstring and on the :doc:`/guide/options` page.",
            ]


def resolve_short_names(app: Sphinx, env: Any, node: Any, contnode: Any) -> Any:
    """A ``py`` reference that did not resolve, linked to the one seqmarl object with that name suffix."""
    if node.get("refdomain") != "py":
        return None
    target = node.get("reftarget", "").lstrip("~.")
    if not target or target.startswith("seqmarl."):
        return None
    domain = env.get_domain("py")
    matches = [name for name in domain.objects if name.startswith("seqmarl.") and name.endswith("." + target)]
    if len(matches) != 1:
        return None
    return domain.resolve_xref(env, node["refdoc"], app.builder, node["reftype"], matches[0], node, contnode)


def setup(app: Sphinx) -> dict[str, Any]:
    app.connect("autodoc-process-docstring", fix_docstring)
    app.connect("missing-reference", resolve_short_names)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
