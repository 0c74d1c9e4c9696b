"""Help texts as an 80-column terminal should show them.

Typer's rich help keeps every line break of a docstring, which breaks sentences in the
middle, shows ``<bool>`` after a flag as if it took a value, Python types
(``<list[str]>``, ``<int range>``) where a value's kind belongs, and ``{key}`` in usage
lines whose descriptions say KEY. :func:`tidy` rewrites a built command tree once, before
its help is shown: paragraphs are reflowed, flags show no value, values show click's
names (TEXT, INTEGER, FLOAT, PATH, ``[a|b]``) and arguments their upper-case name; and
brackets are text, never rich markup, so ``[record]`` shows as written.
"""

from __future__ import annotations

import re
from typing import Any

from rich.markup import escape
from typer import Context
from typer.core import TyperArgument, TyperOption

__all__ = ["kind", "reflow", "tidy"]

_NAMES = {"str": "TEXT", "int": "INTEGER", "float": "FLOAT", "bool": "BOOLEAN"}


def reflow(text: str | None) -> str | None:
    """``text`` with each paragraph on one line (paragraphs are split by a blank line) and
    its brackets shown as written (``[record]`` is a config table, not rich markup)."""
    if not text:
        return text
    paragraphs = re.split(r"\n\s*\n", text.strip())
    return escape("\n\n".join(" ".join(p.split()) for p in paragraphs))


def kind(display_type: str) -> str:
    """Click's name for the value typer shows as ``display_type`` (``<list[str]>`` -> TEXT)."""
    label = display_type.strip("<>")
    if label.startswith("list[") and label.endswith("]"):
        label = label[5:-1]  # a repeatable option takes one value each time
    label = label.removesuffix(" range")
    if "|" in label:
        return f"[{label}]"
    return _NAMES.get(label, label.upper())


class _Option(TyperOption):
    def display_type_rich(self, ctx: Context) -> str | None:
        if self.metavar is not None:
            return self.metavar
        if self.is_flag:
            return None
        return kind(self.display_type(ctx))


class _Argument(TyperArgument):
    def display_type_rich(self, ctx: Context) -> str | None:
        return kind(self.display_type(ctx))

    def _usage_display_name(self) -> str:
        name = self.display_name_raw + ("..." if self.nargs != 1 else "")
        return name if self.required else f"[{name}]"


def tidy(command: Any) -> None:
    """Rewrite ``command`` and every command under it for the help (see the module); a
    command already rewritten is left as it is."""
    if getattr(command, "_tidy", False):
        return
    command._tidy = True
    command.help = reflow(command.help)
    command.get_help_option(Context(command))  # made on first use; make it now
    for param in [*command.params, command._help_option]:
        if param is None:
            continue
        param.help = reflow(getattr(param, "help", None))
        if type(param) is TyperOption:
            param.__class__ = _Option
        elif type(param) is TyperArgument:
            param.__class__ = _Argument
            param.metavar = param.metavar or param.name.upper()
    for sub in getattr(command, "commands", {}).values():
        tidy(sub)
