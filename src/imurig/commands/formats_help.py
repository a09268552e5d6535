"""Help texts that list the registered formats (:mod:`imurig.formats`).

The text is filled in when argparse prints it, not when the parser is built: building the
parser (every ``imurig`` call) then imports no reader or writer.
"""

from __future__ import annotations

import textwrap

from ..formats import REGISTRY

WIDTH = 56  # the help column of an 80-column terminal


class FormatsHelp:
    """A help string whose ``{readers}``, ``{raw}`` and ``{writers}`` are the registered
    orientation readers, raw readers and writer extensions, filled in on first use."""

    def __init__(self, template: str):
        self.template = template

    def __str__(self) -> str:
        text = self.template.format(
            readers=REGISTRY.readers_text(), raw=REGISTRY.readers_text("raw"),
            writers=", ".join(REGISTRY.writer_extensions()))
        # the commands' raw-text help keeps line breaks only: break the long lists here
        return textwrap.fill(text, WIDTH, break_on_hyphens=False)

    # what argparse does with a help string
    def __mod__(self, params) -> str:
        return str(self) % params

    def strip(self) -> str:
        return str(self).strip()

    def __contains__(self, part: str) -> bool:
        return part in str(self)
