"""``.. seqmarl-help:: [command]``: the ``--help`` text of ``seqmarl`` (or of one command).

Rendered from :func:`seqmarl.cli.build_parser` at build time, so the documented flags are the
program's own and cannot drift from it.
"""

from __future__ import annotations

import argparse
import os
from typing import Any

from docutils import nodes
from sphinx.application import Sphinx
from sphinx.util.docutils import SphinxDirective

WIDTH = "90"  # argparse wraps at $COLUMNS


def help_text(command: str | None) -> str:
    """The help of ``seqmarl`` (``command=None``) or of ``seqmarl <command>``."""
    import seqmarl.cli

    previous = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = WIDTH
    try:
        parser = seqmarl.cli.build_parser()
        if command is None:
            return parser.format_help()
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                if command not in action.choices:
                    raise ValueError(f"seqmarl has no command {command!r}; it has {sorted(action.choices)}.")
                return action.choices[command].format_help()
        raise ValueError("seqmarl's parser has no sub-commands")
    finally:
        if previous is None:
            del os.environ["COLUMNS"]
        else:
            os.environ["COLUMNS"] = previous


class SeqmarlHelp(SphinxDirective):
    """The ``--help`` text of ``seqmarl`` or ``seqmarl <command>`` as a literal block."""

    optional_arguments = 1
    has_content = False

    def run(self) -> list[nodes.Node]:
        command = self.arguments[0] if self.arguments else None
        try:
            text = help_text(command)
        except ValueError as exc:
            raise self.error(str(exc)) from exc
        block = nodes.literal_block(text, text)
        block["language"] = "text"
        return [block]


def setup(app: Sphinx) -> dict[str, Any]:
    app.add_directive("seqmarl-help", SeqmarlHelp)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
